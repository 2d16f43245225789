// Backward of rasterize.wgsl, back to front (INRIA's order): each pixel
// starts from its final transmittance and walks its splats from the last
// one it took, recovering T_i = T_{i+1} / (1 - alpha_i) and the colour and
// depth still to come, and adds its share of d(loss)/d(projected splat) with
// `grad_push` from the including file (f32 atomics per lane, summed over the
// subgroup first, or compare-and-swap).
// For C = Σ c_i α_i T_i + T_N bg, D = Σ z_i α_i T_i / A, A = 1 - T_N:
//   dC/dc_i = α_i T_i,  dC/dα_i = c_i T_i - rest_i / (1 - α_i),
//   dA/dα_i = T_N / (1 - α_i),
// with rest_i = Σ_{j>i} c_j α_j T_j + T_N bg; then α = o exp(-σ) unless capped.
// Long lists run window by window from the end, state carried in `state`.
//#include "splat/common/projected.wgsl"
//#include "splat/common/raster_params.wgsl"

const BATCH: u32 = 256u;
// Floats of per-pixel state: T, rest rgb, rest depth.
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

var<workgroup> xy_opacity_depth: array<vec4<f32>, BATCH>;
var<workgroup> conic_s: array<vec4<f32>, BATCH>;
var<workgroup> color_s: array<vec4<f32>, BATCH>;
var<workgroup> ids: array<u32, BATCH>;
// The largest `last` over the tile's pixels: splats at or past it were
// taken by no pixel, so the walk starts below it (gsplat's block maximum).
var<workgroup> tile_last: atomic<u32>;

@compute @workgroup_size(16, 16)
fn rasterize_backward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let tile = wid.x + wid.y * p.tiles_x;
    let px = wid.x * 16u + lid.x;
    let py = wid.y * 16u + lid.y;
    let inside = px < p.width && py < p.height;
    let pix = select(0u, py * p.width + px, inside);
    let centre = vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    let range_start = tile_ranges[2u * tile];
    let range_end = tile_ranges[2u * tile + 1u];
    let lo = min(range_start + p.window_start, range_end);
    let hi = min(lo + p.window_len, range_end);

    // Upstream gradient: v_image holds d rgb (3), d depth, d alpha per pixel.
    let v_rgb = vec3<f32>(v_image[5u * pix], v_image[5u * pix + 1u], v_image[5u * pix + 2u]);
    let v_depth = v_image[5u * pix + 3u];
    let alpha_out = out_alpha[pix];
    let t_final = out_aux[2u * pix + 1u];
    var v_dacc = 0.0;
    var v_alpha = v_image[5u * pix + 4u];
    if alpha_out > 0.0 {
        v_dacc = v_depth / alpha_out;
        v_alpha -= v_depth * out_depth[pix] / alpha_out;
    }
    let last = select(0u, bitcast<u32>(out_aux[2u * pix]), inside);

    var trans = t_final;
    var rest_rgb = t_final * p.background.xyz;
    var rest_depth = 0.0;
    if p.first_window == 0u && inside {
        trans = state[STATE * pix];
        rest_rgb = vec3<f32>(state[STATE * pix + 1u], state[STATE * pix + 2u], state[STATE * pix + 3u]);
        rest_depth = state[STATE * pix + 4u];
    }

    atomicMax(&tile_last, last);
    var top = clamp(workgroupUniformLoad(&tile_last), lo, hi);
    while top > lo {
        let bottom = max(lo, top - min(top, BATCH));
        let count = top - bottom;
        workgroupBarrier();
        if t < count {
            let s = isect_splats[bottom + t];
            let at = s * PROJECTED_STRIDE;
            ids[t] = s;
            xy_opacity_depth[t] = vec4<f32>(projected[at], projected[at + 1u], projected[at + 6u], projected[at + 2u]);
            conic_s[t] = vec4<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u], 0.0);
            color_s[t] = vec4<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u], 0.0);
        }
        workgroupBarrier();
        // With SUBGROUP_SUM (from the including file) every lane must reach
        // grad_push for every entry, live or not; otherwise lanes skip early.
        for (var b = count; b > 0u; b--) {
            let j = bottom + b - 1u;
            var live = inside && j < last;
            if !SUBGROUP_SUM && !live {
                continue;
            }
            let g = xy_opacity_depth[b - 1u];
            let c = conic_s[b - 1u].xyz;
            let d = g.xy - centre;
            let sigma = 0.5 * (c.x * d.x * d.x + c.z * d.y * d.y) + c.y * d.x * d.y;
            live = live && sigma >= 0.0;
            if !SUBGROUP_SUM && !live {
                continue;
            }
            let raw = g.z * exp(-sigma);
            let alpha = min(p.max_alpha, raw);
            live = live && alpha >= p.alpha_threshold;
            var ga = vec4<f32>(0.0);
            var gb = vec4<f32>(0.0);
            var gc = vec2<f32>(0.0);
            if live {
                let t_i = trans / (1.0 - alpha);
                let color = color_s[b - 1u].xyz;
                let w = alpha * t_i;
                let v_a = dot(v_rgb, color * t_i - rest_rgb / (1.0 - alpha))
                    + v_dacc * (g.w * t_i - rest_depth / (1.0 - alpha))
                    + v_alpha * t_final / (1.0 - alpha);
                var v_opacity = 0.0;
                var v_sigma = 0.0;
                if raw <= p.max_alpha {
                    v_opacity = v_a * exp(-sigma);
                    v_sigma = -v_a * alpha;
                }
                let v_mean = v_sigma * vec2<f32>(c.x * d.x + c.y * d.y, c.z * d.y + c.y * d.x);
                let v_conic = v_sigma * vec3<f32>(0.5 * d.x * d.x, d.x * d.y, 0.5 * d.y * d.y);
                let v_color = v_rgb * w;
                // The V_PROJECTED layout: mean2d, conic, opacity, rgb, depth.
                ga = vec4<f32>(v_mean, v_conic.xy);
                gb = vec4<f32>(v_conic.z, v_opacity, v_color.xy);
                gc = vec2<f32>(v_color.z, v_dacc * w);
                rest_rgb += color * w;
                rest_depth += g.w * w;
                trans = t_i;
            }
            grad_push(ids[b - 1u] * V_PROJECTED_STRIDE, ga, gb, gc, live);
        }
        top = bottom;
    }
    if inside && p.last_window == 0u {
        state[STATE * pix] = trans;
        state[STATE * pix + 1u] = rest_rgb.x;
        state[STATE * pix + 2u] = rest_rgb.y;
        state[STATE * pix + 3u] = rest_rgb.z;
        state[STATE * pix + 4u] = rest_depth;
    }
}
