// Backward of rasterize.wgsl with one splat per lane (Atomics::PerTile):
// the per-pixel backward (rasterize_backward.part.wgsl) turned on its side,
// so that a splat's gradient is summed over the tile's pixels in a lane's
// registers and written with one atomic add per value per tile instead of
// one per pixel (on llvmpipe every float atomic is a serialised
// compare-and-swap loop per lane: the per-pixel pass spends most of a
// training step on them).
//
// Each subgroup takes the tile's list back to front, a subgroup's width of
// splats at a time (lane 0 the back-most), and walks its share of the
// tile's pixels. For one pixel the lanes hold consecutive splats, so the
// back-to-front recurrences of the per-pixel pass become scans over lanes:
//   T before splat l  = T_carry / Π_{k ≤ l} (1 - α_k)   (inclusive product),
//   rest behind it    = rest_carry + Σ_{k < l} c_k α_k T_k  (exclusive sum),
// with α_k = 0 for a splat the pixel did not take. The gradient of each
// (pixel, splat) pair is then the per-pixel pass's formula term for term;
// the pixel's carry (T, rest rgb, rest depth) moves to the front of the
// group and waits in workgroup memory for the next group. Only a
// subgroup's first lane touches the carry (broadcast to the others), so
// no two invocations share a workgroup word. Long lists run window by
// window from the end, the carry kept in `state` between dispatches.
// Checked against the per-pixel variants and against central finite
// differences of the CPU twin src/splat/reference.rs::rasterize
// (tests/splat/rasterize.rs).
//#include "splat/common/projected.wgsl"
//#include "splat/common/raster_params.wgsl"

override WG: u32 = 8u;
const TILE: u32 = 16u;
const TILE_PIXELS: u32 = 256u;
// Floats of per-pixel state between windows: T, rest rgb, rest depth.
const STATE: u32 = 5u;

@group(0) @binding(0) var<uniform> p: RasterParams;
@group(0) @binding(1) var<storage, read> projected: array<f32>;
@group(0) @binding(2) var<storage, read> isect_splats: array<u32>;
@group(0) @binding(3) var<storage, read> tile_ranges: array<u32>;
@group(0) @binding(4) var<storage, read_write> state: array<f32>;
@group(0) @binding(5) var<storage, read> out_depth: array<f32>;
@group(0) @binding(6) var<storage, read> out_alpha: array<f32>;
@group(0) @binding(7) var<storage, read> out_aux: array<f32>;
@group(0) @binding(8) var<storage, read> v_image: array<f32>;

// Per pixel of the tile: T and rest rgb, rest depth.
var<workgroup> carry: array<vec4<f32>, TILE_PIXELS>;
var<workgroup> carry_depth: array<f32, TILE_PIXELS>;

@compute @workgroup_size(WG)
fn rasterize_backward(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
    @builtin(subgroup_size) width: u32,
    @builtin(subgroup_id) sid: u32,
    @builtin(num_subgroups) subgroups: u32,
) {
    let tile = wid.x + wid.y * p.tiles_x;
    let range_start = tile_ranges[2u * tile];
    let range_end = tile_ranges[2u * tile + 1u];
    let lo = min(range_start + p.window_start, range_end);
    let hi = min(lo + p.window_len, range_end);
    let first_lane = lane == 0u;

    // This subgroup's pixels are q = sid, sid + subgroups, ...
    if first_lane {
        for (var q = sid; q < TILE_PIXELS; q += subgroups) {
            let px = wid.x * TILE + q % TILE;
            let py = wid.y * TILE + q / TILE;
            if px >= p.width || py >= p.height {
                continue;
            }
            let pix = py * p.width + px;
            if p.first_window != 0u {
                let t_final = out_aux[2u * pix + 1u];
                carry[q] = vec4<f32>(t_final, t_final * p.background.xyz);
                carry_depth[q] = 0.0;
            } else {
                let at = STATE * pix;
                carry[q] = vec4<f32>(state[at], state[at + 1u], state[at + 2u], state[at + 3u]);
                carry_depth[q] = state[at + 4u];
            }
        }
    }

    var top = hi;
    while top > lo {
        let bottom = top - min(top - lo, width);
        let in_group = lane < top - bottom;
        // This lane's splat: j = top - 1 - lane.
        let j = select(bottom, top - 1u - lane, in_group);
        let s = isect_splats[j];
        let at = s * PROJECTED_STRIDE;
        let mean = vec2<f32>(projected[at], projected[at + 1u]);
        let depth = projected[at + 2u];
        let conic = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
        let opacity = projected[at + 6u];
        let color = vec3<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u]);
        var ga = vec4<f32>(0.0);
        var gb = vec4<f32>(0.0);
        var gc = vec2<f32>(0.0);
        for (var q = sid; q < TILE_PIXELS; q += subgroups) {
            let px = wid.x * TILE + q % TILE;
            let py = wid.y * TILE + q / TILE;
            if px >= p.width || py >= p.height {
                continue;
            }
            let pix = py * p.width + px;
            // One past the last splat this pixel took: none of this group's
            // when it is at or before the group's front.
            let last = bitcast<u32>(out_aux[2u * pix]);
            if last <= bottom {
                continue;
            }
            let d = mean - vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
            let sigma = 0.5 * (conic.x * d.x * d.x + conic.z * d.y * d.y) + conic.y * d.x * d.y;
            let raw = opacity * exp(-sigma);
            let alpha = min(p.max_alpha, raw);
            let live = in_group && j < last && sigma >= 0.0 && alpha >= p.alpha_threshold;
            if !subgroupAny(live) {
                continue;
            }
            var c = vec4<f32>(0.0);
            var cd = 0.0;
            if first_lane {
                c = carry[q];
                cd = carry_depth[q];
            }
            c = subgroupBroadcastFirst(c);
            cd = subgroupBroadcastFirst(cd);
            let a = select(0.0, alpha, live);
            let t_i = c.x / subgroupInclusiveMul(1.0 - a);
            let w = a * t_i;
            let cw = vec4<f32>(color * w, depth * w);
            let behind = subgroupExclusiveAdd(cw);
            if live {
                // Upstream gradient: v_image holds d rgb (3), d depth, d alpha.
                let v_rgb = vec3<f32>(v_image[5u * pix], v_image[5u * pix + 1u], v_image[5u * pix + 2u]);
                let alpha_out = out_alpha[pix];
                var v_dacc = 0.0;
                var v_alpha = v_image[5u * pix + 4u];
                if alpha_out > 0.0 {
                    v_dacc = v_image[5u * pix + 3u] / alpha_out;
                    v_alpha -= v_image[5u * pix + 3u] * out_depth[pix] / alpha_out;
                }
                let t_final = out_aux[2u * pix + 1u];
                let rest_rgb = c.yzw + behind.xyz;
                let rest_depth = cd + behind.w;
                let v_a = dot(v_rgb, color * t_i - rest_rgb / (1.0 - alpha))
                    + v_dacc * (depth * t_i - rest_depth / (1.0 - alpha))
                    + v_alpha * t_final / (1.0 - alpha);
                var v_opacity = 0.0;
                var v_sigma = 0.0;
                if raw <= p.max_alpha {
                    v_opacity = v_a * exp(-sigma);
                    v_sigma = -v_a * alpha;
                }
                let v_mean = v_sigma * vec2<f32>(conic.x * d.x + conic.y * d.y, conic.z * d.y + conic.y * d.x);
                let v_conic = v_sigma * vec3<f32>(0.5 * d.x * d.x, d.x * d.y, 0.5 * d.y * d.y);
                let v_color = v_rgb * w;
                // The V_PROJECTED layout: mean2d, conic, opacity, rgb, depth.
                ga += vec4<f32>(v_mean, v_conic.xy);
                gb += vec4<f32>(v_conic.z, v_opacity, v_color.xy);
                gc += vec2<f32>(v_color.z, v_dacc * w);
            }
            let through = subgroupMul(1.0 - a);
            let all = subgroupAdd(cw);
            if first_lane {
                carry[q] = vec4<f32>(c.x / through, c.yzw + all.xyz);
                carry_depth[q] = cd + all.w;
            }
        }
        let touched = any(ga != vec4<f32>(0.0)) || any(gb != vec4<f32>(0.0)) || any(gc != vec2<f32>(0.0));
        grad_push(s * V_PROJECTED_STRIDE, ga, gb, gc, in_group && touched);
        top = bottom;
    }

    if first_lane && p.last_window == 0u {
        for (var q = sid; q < TILE_PIXELS; q += subgroups) {
            let px = wid.x * TILE + q % TILE;
            let py = wid.y * TILE + q / TILE;
            if px >= p.width || py >= p.height {
                continue;
            }
            let at = STATE * (py * p.width + px);
            state[at] = carry[q].x;
            state[at + 1u] = carry[q].y;
            state[at + 2u] = carry[q].z;
            state[at + 3u] = carry[q].w;
            state[at + 4u] = carry_depth[q];
        }
    }
}
