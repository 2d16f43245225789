// Backward of rasterize_strips.wgsl in its layout (Atomics::Strips): one
// workgroup of 8 invocations per tile, each holding two rows of the tile
// (32 pixels, eight vec4 of four neighbours) in registers and walking the
// tile's list back to front as rasterize_backward.part.wgsl does per pixel
// (T_i = T_{i+1} / (1 - alpha_i), the colour and depth still to come in
// `rest`). Each splat is read once per invocation, its gradient summed
// over the invocation's 32 pixels in registers and added with one
// `grad_push` (from the including file) per invocation: 32 times fewer
// atomics than one per pixel, and no storage or workgroup load per pixel
// (llvmpipe turns each into a scalar loop over its lanes). As in
// rasterize_strips.wgsl, every private-array index is a constant after
// inlining, so the arrays stay in registers.
// For C = Σ c_i α_i T_i + T_N bg, D = Σ z_i α_i T_i / A, A = 1 - T_N:
//   dC/dc_i = α_i T_i,  dC/dα_i = c_i T_i - rest_i / (1 - α_i),
//   dA/dα_i = T_N / (1 - α_i),
// with rest_i = Σ_{j>i} c_j α_j T_j + T_N bg; then α = o exp(-σ) unless capped.
// Long lists run window by window from the end, state carried in `state`.
//#include "splat/common/projected.wgsl"
//#include "splat/common/raster_params.wgsl"
//#include "splat/common/strips.wgsl"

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

// A lane's 32 pixels, four to a vector: index k = row * 4 + quad.
// Carried back to front:
var<private> trans: array<vec4<f32>, 8>;
var<private> rest_r: array<vec4<f32>, 8>;
var<private> rest_g: array<vec4<f32>, 8>;
var<private> rest_b: array<vec4<f32>, 8>;
var<private> rest_d: array<vec4<f32>, 8>;
// Fixed per pixel: the upstream gradient, T_N, one past the last splat taken.
var<private> v_r: array<vec4<f32>, 8>;
var<private> v_g: array<vec4<f32>, 8>;
var<private> v_b: array<vec4<f32>, 8>;
var<private> v_dacc: array<vec4<f32>, 8>;
var<private> v_alpha: array<vec4<f32>, 8>;
var<private> t_final: array<vec4<f32>, 8>;
var<private> last: array<vec4<u32>, 8>;
// The largest `last` over the tile's pixels: splats at or past it were
// taken by no pixel, so the walk starts below it (gsplat's block maximum).
var<workgroup> tile_last: atomic<u32>;
// One splat's gradient summed over the lane's pixels, per quad component.
var<private> g_mean_x: vec4<f32>;
var<private> g_mean_y: vec4<f32>;
var<private> g_conic_a: vec4<f32>;
var<private> g_conic_b: vec4<f32>;
var<private> g_conic_c: vec4<f32>;
var<private> g_opacity: vec4<f32>;
var<private> g_r: vec4<f32>;
var<private> g_g: vec4<f32>;
var<private> g_b: vec4<f32>;
var<private> g_depth: vec4<f32>;

fn begin_pixel(k: u32, c: u32, x: u32, y: u32) {
    let pix = y * p.width + x;
    v_r[k][c] = v_image[5u * pix];
    v_g[k][c] = v_image[5u * pix + 1u];
    v_b[k][c] = v_image[5u * pix + 2u];
    let v_depth = v_image[5u * pix + 3u];
    let alpha_out = out_alpha[pix];
    var v_d = 0.0;
    var v_a = v_image[5u * pix + 4u];
    if alpha_out > 0.0 {
        v_d = v_depth / alpha_out;
        v_a -= v_depth * out_depth[pix] / alpha_out;
    }
    v_dacc[k][c] = v_d;
    v_alpha[k][c] = v_a;
    last[k][c] = bitcast<u32>(out_aux[2u * pix]);
    let t_n = out_aux[2u * pix + 1u];
    t_final[k][c] = t_n;
    if p.first_window != 0u {
        trans[k][c] = t_n;
        rest_r[k][c] = t_n * p.background.x;
        rest_g[k][c] = t_n * p.background.y;
        rest_b[k][c] = t_n * p.background.z;
        rest_d[k][c] = 0.0;
    } else {
        let at = STATE * pix;
        trans[k][c] = state[at];
        rest_r[k][c] = state[at + 1u];
        rest_g[k][c] = state[at + 2u];
        rest_b[k][c] = state[at + 3u];
        rest_d[k][c] = state[at + 4u];
    }
}

fn begin_quad(k: u32, origin: vec2<u32>) {
    // Pixels outside the image take no splat (last = 0) and get no gradient.
    trans[k] = vec4<f32>(1.0);
    rest_r[k] = vec4<f32>(0.0);
    rest_g[k] = vec4<f32>(0.0);
    rest_b[k] = vec4<f32>(0.0);
    rest_d[k] = vec4<f32>(0.0);
    v_r[k] = vec4<f32>(0.0);
    v_g[k] = vec4<f32>(0.0);
    v_b[k] = vec4<f32>(0.0);
    v_dacc[k] = vec4<f32>(0.0);
    v_alpha[k] = vec4<f32>(0.0);
    t_final[k] = vec4<f32>(1.0);
    last[k] = vec4<u32>(0u);
    let y = pixel_y(origin, k);
    let x = pixel_x(origin, k);
    if y >= p.height {
        return;
    }
    if x[0] < p.width {
        begin_pixel(k, 0u, x[0], y);
    }
    if x[1] < p.width {
        begin_pixel(k, 1u, x[1], y);
    }
    if x[2] < p.width {
        begin_pixel(k, 2u, x[2], y);
    }
    if x[3] < p.width {
        begin_pixel(k, 3u, x[3], y);
    }
}

fn end_pixel(k: u32, c: u32, x: u32, y: u32) {
    if x >= p.width || y >= p.height {
        return;
    }
    let at = STATE * (y * p.width + x);
    state[at] = trans[k][c];
    state[at + 1u] = rest_r[k][c];
    state[at + 2u] = rest_g[k][c];
    state[at + 3u] = rest_b[k][c];
    state[at + 4u] = rest_d[k][c];
}

fn end_quad(k: u32, origin: vec2<u32>) {
    let y = pixel_y(origin, k);
    let x = pixel_x(origin, k);
    end_pixel(k, 0u, x[0], y);
    end_pixel(k, 1u, x[1], y);
    end_pixel(k, 2u, x[2], y);
    end_pixel(k, 3u, x[3], y);
}

// Splat `index` (mean, opacity, depth in g; conic c) over quad k.
fn differentiate(k: u32, origin: vec2<u32>, g: vec4<f32>, c: vec3<f32>, color: vec3<f32>, index: u32) {
    let dx = g.x - (vec4<f32>(pixel_x(origin, k)) + 0.5);
    let dy = g.y - (f32(pixel_y(origin, k)) + 0.5);
    let sigma = 0.5 * (c.x * dx * dx + c.z * dy * dy) + c.y * dx * dy;
    let raw = g.z * exp(-sigma);
    let alpha = min(vec4<f32>(p.max_alpha), raw);
    let live = (vec4<u32>(index) < last[k]) & (sigma >= vec4<f32>(0.0))
        & (alpha >= vec4<f32>(p.alpha_threshold));
    let through = 1.0 - alpha;
    let t_i = trans[k] / through;
    let w = select(vec4<f32>(0.0), alpha * t_i, live);
    let v_a = v_r[k] * (color.x * t_i - rest_r[k] / through)
        + v_g[k] * (color.y * t_i - rest_g[k] / through)
        + v_b[k] * (color.z * t_i - rest_b[k] / through)
        + v_dacc[k] * (g.w * t_i - rest_d[k] / through)
        + v_alpha[k] * t_final[k] / through;
    let free = live & (raw <= vec4<f32>(p.max_alpha));
    let v_sigma = select(vec4<f32>(0.0), -v_a * alpha, free);
    g_opacity += select(vec4<f32>(0.0), v_a * exp(-sigma), free);
    // Selected, not multiplied by a zero: a poisoned splat's NaN offsets
    // stay out of its gradient as they stay out of the per-pixel pass's.
    let zero = vec4<f32>(0.0);
    g_mean_x += select(zero, v_sigma * (c.x * dx + c.y * dy), free);
    g_mean_y += select(zero, v_sigma * (c.z * dy + c.y * dx), free);
    g_conic_a += select(zero, v_sigma * 0.5 * dx * dx, free);
    g_conic_b += select(zero, v_sigma * dx * dy, free);
    g_conic_c += select(zero, v_sigma * 0.5 * dy * dy, free);
    g_r += v_r[k] * w;
    g_g += v_g[k] * w;
    g_b += v_b[k] * w;
    g_depth += v_dacc[k] * w;
    rest_r[k] += color.x * w;
    rest_g[k] += color.y * w;
    rest_b[k] += color.z * w;
    rest_d[k] += g.w * w;
    trans[k] = select(trans[k], t_i, live);
}

fn largest(v: vec4<u32>) -> u32 {
    return max(max(v.x, v.y), max(v.z, v.w));
}

fn total(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

@compute @workgroup_size(8)
fn rasterize_backward(
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let tile = wid.x + wid.y * p.tiles_x;
    let origin = strip_origin(wid, lane);
    let range_start = tile_ranges[2u * tile];
    let range_end = tile_ranges[2u * tile + 1u];
    let lo = min(range_start + p.window_start, range_end);
    let hi = min(lo + p.window_len, range_end);

    begin_quad(0u, origin);
    begin_quad(1u, origin);
    begin_quad(2u, origin);
    begin_quad(3u, origin);
    begin_quad(4u, origin);
    begin_quad(5u, origin);
    begin_quad(6u, origin);
    begin_quad(7u, origin);
    let lane_last = max(max(max(largest(last[0]), largest(last[1])), max(largest(last[2]), largest(last[3]))),
        max(max(largest(last[4]), largest(last[5])), max(largest(last[6]), largest(last[7]))));
    atomicMax(&tile_last, lane_last);
    let end = clamp(workgroupUniformLoad(&tile_last), lo, hi);

    for (var top = end; top > lo; top--) {
        let j = top - 1u;
        let s = isect_splats[j];
        let at = s * PROJECTED_STRIDE;
        let g = vec4<f32>(projected[at], projected[at + 1u], projected[at + 6u], projected[at + 2u]);
        let c = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
        let color = vec3<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u]);
        g_mean_x = vec4<f32>(0.0);
        g_mean_y = vec4<f32>(0.0);
        g_conic_a = vec4<f32>(0.0);
        g_conic_b = vec4<f32>(0.0);
        g_conic_c = vec4<f32>(0.0);
        g_opacity = vec4<f32>(0.0);
        g_r = vec4<f32>(0.0);
        g_g = vec4<f32>(0.0);
        g_b = vec4<f32>(0.0);
        g_depth = vec4<f32>(0.0);
        differentiate(0u, origin, g, c, color, j);
        differentiate(1u, origin, g, c, color, j);
        differentiate(2u, origin, g, c, color, j);
        differentiate(3u, origin, g, c, color, j);
        differentiate(4u, origin, g, c, color, j);
        differentiate(5u, origin, g, c, color, j);
        differentiate(6u, origin, g, c, color, j);
        differentiate(7u, origin, g, c, color, j);
        // The V_PROJECTED layout: mean2d, conic, opacity, rgb, depth.
        let ga = vec4<f32>(total(g_mean_x), total(g_mean_y), total(g_conic_a), total(g_conic_b));
        let gb = vec4<f32>(total(g_conic_c), total(g_opacity), total(g_r), total(g_g));
        let gc = vec2<f32>(total(g_b), total(g_depth));
        let touched = any(ga != vec4<f32>(0.0)) || any(gb != vec4<f32>(0.0)) || any(gc != vec2<f32>(0.0));
        grad_push(s * V_PROJECTED_STRIDE, ga, gb, gc, touched);
    }

    if p.last_window == 0u {
        end_quad(0u, origin);
        end_quad(1u, origin);
        end_quad(2u, origin);
        end_quad(3u, origin);
        end_quad(4u, origin);
        end_quad(5u, origin);
        end_quad(6u, origin);
        end_quad(7u, origin);
    }
}
