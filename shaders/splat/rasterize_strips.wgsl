// rasterize.wgsl laid out for CPU adapters (Forward::Strips): one
// workgroup of 8 invocations per 16x16 tile, each invocation compositing
// two rows of the tile (32 pixels, as eight vec4 of four neighbours) in
// registers. llvmpipe runs an invocation group as one 8-wide SIMD vector
// and turns every storage or workgroup load inside a loop into a scalar
// loop over the lanes, so the per-pixel layout (one pixel per invocation,
// each splat's ten floats read from workgroup memory per pixel) spends its
// time on loads; here each splat is read once per 32 pixels of a lane and
// the pixel work is straight-line vector code (no loop over pixels, so
// only one loop iteration per splat counts against llvmpipe's budget).
// Same arithmetic, order and cut-offs as rasterize.wgsl, so the two agree
// to the last bits but for exp's rounding. CPU twin:
// src/splat/reference.rs::rasterize.
//#include "splat/common/projected.wgsl"
//#include "splat/common/raster_params.wgsl"
//#include "splat/common/strips.wgsl"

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

// A lane's 32 pixels, four to a vector: index k = row * 4 + quad.
var<private> trans: array<vec4<f32>, 8>;
var<private> red: array<vec4<f32>, 8>;
var<private> green: array<vec4<f32>, 8>;
var<private> blue: array<vec4<f32>, 8>;
var<private> depth_sum: array<vec4<f32>, 8>;
var<private> weight: array<vec4<f32>, 8>;
var<private> last: array<vec4<u32>, 8>;
var<private> done: array<vec4<bool>, 8>;

// One splat over the four pixels of quad k (front to back).
fn composite(k: u32, origin: vec2<u32>, g: vec4<f32>, c: vec3<f32>, color: vec3<f32>, index: u32) {
    let dx = g.x - (vec4<f32>(pixel_x(origin, k)) + 0.5);
    let dy = g.y - (f32(pixel_y(origin, k)) + 0.5);
    let sigma = 0.5 * (c.x * dx * dx + c.z * dy * dy) + c.y * dx * dy;
    let alpha = min(vec4<f32>(p.max_alpha), g.z * exp(-sigma));
    let t = trans[k];
    let next = t * (1.0 - alpha);
    let live = !done[k] & (sigma >= vec4<f32>(0.0)) & (alpha >= vec4<f32>(p.alpha_threshold));
    let stop = live & (next <= vec4<f32>(p.transmittance_min));
    let take = live & !stop;
    let w = select(vec4<f32>(0.0), alpha * t, take);
    red[k] += color.x * w;
    green[k] += color.y * w;
    blue[k] += color.z * w;
    depth_sum[k] += g.w * w;
    weight[k] += w;
    trans[k] = select(t, next, take);
    last[k] = select(last[k], vec4<u32>(index + 1u), take);
    done[k] = done[k] | stop;
}

fn composite_all(origin: vec2<u32>, g: vec4<f32>, c: vec3<f32>, color: vec3<f32>, index: u32) {
    composite(0u, origin, g, c, color, index);
    composite(1u, origin, g, c, color, index);
    composite(2u, origin, g, c, color, index);
    composite(3u, origin, g, c, color, index);
    composite(4u, origin, g, c, color, index);
    composite(5u, origin, g, c, color, index);
    composite(6u, origin, g, c, color, index);
    composite(7u, origin, g, c, color, index);
}

// Every index into the private arrays is a constant once the calls are
// inlined (no loop over k or c), so the arrays live in registers: one
// dynamic index would put them all in scratch memory, read lane by lane.
fn all_done() -> bool {
    return all(done[0]) && all(done[1]) && all(done[2]) && all(done[3])
        && all(done[4]) && all(done[5]) && all(done[6]) && all(done[7]);
}

fn begin_pixel(k: u32, c: u32, x: u32, y: u32) {
    let at = STATE * (y * p.width + x);
    trans[k][c] = state[at];
    red[k][c] = state[at + 1u];
    green[k][c] = state[at + 2u];
    blue[k][c] = state[at + 3u];
    depth_sum[k][c] = state[at + 4u];
    weight[k][c] = state[at + 5u];
    last[k][c] = bitcast<u32>(state[at + 6u]);
    done[k][c] = bitcast<u32>(state[at + 7u]) != 0u;
}

fn begin_quad(k: u32, origin: vec2<u32>, range_start: u32) {
    trans[k] = vec4<f32>(1.0);
    red[k] = vec4<f32>(0.0);
    green[k] = vec4<f32>(0.0);
    blue[k] = vec4<f32>(0.0);
    depth_sum[k] = vec4<f32>(0.0);
    weight[k] = vec4<f32>(0.0);
    last[k] = vec4<u32>(range_start);
    let y = pixel_y(origin, k);
    let x = pixel_x(origin, k);
    let outside = (x >= vec4<u32>(p.width)) | vec4<bool>(y >= p.height);
    done[k] = outside;
    if p.first_window == 0u {
        if !outside[0] {
            begin_pixel(k, 0u, x[0], y);
        }
        if !outside[1] {
            begin_pixel(k, 1u, x[1], y);
        }
        if !outside[2] {
            begin_pixel(k, 2u, x[2], y);
        }
        if !outside[3] {
            begin_pixel(k, 3u, x[3], y);
        }
    }
}

fn end_pixel(k: u32, c: u32, x: u32, y: u32) {
    if x >= p.width || y >= p.height {
        return;
    }
    let pix = y * p.width + x;
    if p.last_window == 0u {
        let at = STATE * pix;
        state[at] = trans[k][c];
        state[at + 1u] = red[k][c];
        state[at + 2u] = green[k][c];
        state[at + 3u] = blue[k][c];
        state[at + 4u] = depth_sum[k][c];
        state[at + 5u] = weight[k][c];
        state[at + 6u] = bitcast<f32>(last[k][c]);
        state[at + 7u] = bitcast<f32>(select(0u, 1u, done[k][c]));
        return;
    }
    let rgb = vec3<f32>(red[k][c], green[k][c], blue[k][c]) + trans[k][c] * p.background.xyz;
    out_rgb[3u * pix] = rgb.x;
    out_rgb[3u * pix + 1u] = rgb.y;
    out_rgb[3u * pix + 2u] = rgb.z;
    out_alpha[pix] = weight[k][c];
    out_depth[pix] = select(0.0, depth_sum[k][c] / weight[k][c], weight[k][c] > 0.0);
    out_aux[2u * pix] = bitcast<f32>(last[k][c]);
    out_aux[2u * pix + 1u] = trans[k][c];
}

fn end_quad(k: u32, origin: vec2<u32>) {
    let y = pixel_y(origin, k);
    let x = pixel_x(origin, k);
    end_pixel(k, 0u, x[0], y);
    end_pixel(k, 1u, x[1], y);
    end_pixel(k, 2u, x[2], y);
    end_pixel(k, 3u, x[3], y);
}

@compute @workgroup_size(8)
fn rasterize_forward(
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
) {
    let tile = wid.x + wid.y * p.tiles_x;
    let origin = strip_origin(wid, lane);
    let range_start = tile_ranges[2u * tile];
    let range_end = tile_ranges[2u * tile + 1u];
    let lo = min(range_start + p.window_start, range_end);
    let hi = min(lo + p.window_len, range_end);

    begin_quad(0u, origin, range_start);
    begin_quad(1u, origin, range_start);
    begin_quad(2u, origin, range_start);
    begin_quad(3u, origin, range_start);
    begin_quad(4u, origin, range_start);
    begin_quad(5u, origin, range_start);
    begin_quad(6u, origin, range_start);
    begin_quad(7u, origin, range_start);

    for (var j = lo; j < hi; j++) {
        if all_done() {
            break;
        }
        let at = isect_splats[j] * PROJECTED_STRIDE;
        let g = vec4<f32>(projected[at], projected[at + 1u], projected[at + 6u], projected[at + 2u]);
        let c = vec3<f32>(projected[at + 3u], projected[at + 4u], projected[at + 5u]);
        let color = vec3<f32>(projected[at + 7u], projected[at + 8u], projected[at + 9u]);
        composite_all(origin, g, c, color, j);
    }

    end_quad(0u, origin);
    end_quad(1u, origin);
    end_quad(2u, origin);
    end_quad(3u, origin);
    end_quad(4u, origin);
    end_quad(5u, origin);
    end_quad(6u, origin);
    end_quad(7u, origin);
}
