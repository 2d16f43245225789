// Front-to-back compositing of the tile-sorted splats: one workgroup per
// 16x16 tile, one invocation per pixel, splats staged 256 at a time in
// workgroup memory. alpha = min(max_alpha, o exp(-sigma)); contributions
// below the threshold are skipped; a pixel stops before the splat that
// would take its transmittance to or below transmittance_min.
// Long tile lists run as several dispatches over windows of the list, the
// per-pixel state carried in `state` (llvmpipe ends an invocation after
// 65,535 loop iterations). CPU twin: src/splat/reference.rs::rasterize.
//#include "splat/common/projected.wgsl"
//#include "splat/common/raster_params.wgsl"

const BATCH: u32 = 256u;
// Floats of per-pixel state: T, rgb, depth sum, weight sum, last (bits), done (bits).
const STATE: u32 = 8u;


@group(0) @binding(0) var<uniform> p: RasterParams;
@group(0) @binding(1) var<storage, read> projected: array<f32>;
@group(0) @binding(2) var<storage, read> isect_splats: array<u32>;
@group(0) @binding(3) var<storage, read> tile_ranges: array<u32>;
@group(0) @binding(4) var<storage, read_write> state: array<f32>;
@group(0) @binding(5) var<storage, read_write> out_rgb: array<f32>;
@group(0) @binding(6) var<storage, read_write> out_depth: array<f32>;
@group(0) @binding(7) var<storage, read_write> out_alpha: array<f32>;
// Per pixel for the backward pass: one past the last splat it took (an
// index into the sorted list, as bits) and its final transmittance.
@group(0) @binding(8) var<storage, read_write> out_aux: array<f32>;

var<workgroup> xy_opacity_depth: array<vec4<f32>, BATCH>;
var<workgroup> conic_s: array<vec4<f32>, BATCH>;
var<workgroup> color_s: array<vec4<f32>, BATCH>;

@compute @workgroup_size(16, 16)
fn rasterize_forward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let tile = wid.x + wid.y * p.tiles_x;
    let px = wid.x * 16u + lid.x;
    let py = wid.y * 16u + lid.y;
    let inside = px < p.width && py < p.height;
    let pix = py * p.width + px;
    let centre = vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    let range_start = tile_ranges[2u * tile];
    let range_end = tile_ranges[2u * tile + 1u];
    let lo = min(range_start + p.window_start, range_end);
    let hi = min(lo + p.window_len, range_end);

    var trans = 1.0;
    var rgb = vec3<f32>(0.0);
    var depth = 0.0;
    // Σ αᵢ Tᵢ = 1 - T, summed so that a faint pixel's alpha keeps its
    // precision (1 - T rounds to 0 in f32 below 6e-8).
    var weight = 0.0;
    var last = range_start;
    var done = false;
    if p.first_window == 0u && inside {
        trans = state[STATE * pix];
        rgb = vec3<f32>(state[STATE * pix + 1u], state[STATE * pix + 2u], state[STATE * pix + 3u]);
        depth = state[STATE * pix + 4u];
        weight = state[STATE * pix + 5u];
        last = bitcast<u32>(state[STATE * pix + 6u]);
        done = bitcast<u32>(state[STATE * pix + 7u]) != 0u;
    }
    done = done || !inside;

    for (var base = lo; base < hi; base += BATCH) {
        workgroupBarrier();
        let k = base + t;
        if k < hi {
            let s = isect_splats[k];
            let at = s * PROJECTED_STRIDE;
            xy_opacity_depth[t] = vec4<f32>(projected[at], projected[at + 1u], projected[at + 6u], projected[at + 2u]);
            conic_s[t] = vec4<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u], 0.0);
            color_s[t] = vec4<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u], 0.0);
        }
        workgroupBarrier();
        let count = min(BATCH, hi - base);
        for (var b = 0u; b < count; b++) {
            if done {
                break;
            }
            let g = xy_opacity_depth[b];
            let c = conic_s[b].xyz;
            let d = g.xy - centre;
            let sigma = 0.5 * (c.x * d.x * d.x + c.z * d.y * d.y) + c.y * d.x * d.y;
            if sigma < 0.0 {
                continue;
            }
            let alpha = min(p.max_alpha, g.z * exp(-sigma));
            if alpha < p.alpha_threshold {
                continue;
            }
            let next = trans * (1.0 - alpha);
            if next <= p.transmittance_min {
                done = true;
                break;
            }
            rgb += color_s[b].xyz * (alpha * trans);
            depth += g.w * (alpha * trans);
            weight += alpha * trans;
            trans = next;
            last = base + b + 1u;
        }
    }
    if !inside {
        return;
    }
    if p.last_window == 0u {
        state[STATE * pix] = trans;
        state[STATE * pix + 1u] = rgb.x;
        state[STATE * pix + 2u] = rgb.y;
        state[STATE * pix + 3u] = rgb.z;
        state[STATE * pix + 4u] = depth;
        state[STATE * pix + 5u] = weight;
        state[STATE * pix + 6u] = bitcast<f32>(last);
        state[STATE * pix + 7u] = bitcast<f32>(select(0u, 1u, done));
        return;
    }
    let final_rgb = rgb + trans * p.background.xyz;
    out_rgb[3u * pix] = final_rgb.x;
    out_rgb[3u * pix + 1u] = final_rgb.y;
    out_rgb[3u * pix + 2u] = final_rgb.z;
    out_alpha[pix] = weight;
    out_depth[pix] = select(0.0, depth / weight, weight > 0.0);
    out_aux[2u * pix] = bitcast<f32>(last);
    out_aux[2u * pix + 1u] = trans;
}
