// Resampling with PyTorch's exact index conventions: bilinear and bicubic
// interpolation (F.interpolate), grid_sample (bilinear, zeros/border
// padding) and 2x2 average pooling; and jax.image.resize's antialiased
// bilinear. Tensors are NCHW.
//#include "common/grid.wgsl"

override WG: u32 = 256u;

struct ResizeParams {
    planes: u32,
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    align_corners: u32,
    // Source pixels per destination pixel. PyTorch uses in/out, or 1/scale_factor
    // when the caller passed scale_factor (transformers' DINOv2 does).
    scale_h: f32,
    scale_w: f32,
    // Output rows row0 .. row0 + rows of the out_h x out_w result are written
    // (a band, so large outputs can be produced under the binding limit).
    row0: u32,
    rows: u32,
    _pad0: u32,
    _pad1: u32,
}

struct GridParams {
    n: u32,
    c: u32,
    in_h: u32,
    in_w: u32,
    // Grid points per batch item (grid is [n, points, 2] of (x, y) in [-1, 1]).
    points: u32,
    align_corners: u32,
    // 0 = zeros, 1 = border.
    padding: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> rp: ResizeParams;
@group(0) @binding(0) var<uniform> gp: GridParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(2) var<storage, read> grid: array<f32>;
@group(0) @binding(3) var<storage, read_write> sampled: array<f32>;

// Output pixel (column, row, plane) of invocation i of a resize, which
// writes rows row0 .. row0 + rows of each plane.
fn band_pixel(i: u32) -> vec3<u32> {
    return vec3<u32>(i % rp.out_w, rp.row0 + (i / rp.out_w) % rp.rows, i / (rp.out_w * rp.rows));
}

// area_pixel_compute_source_index in ATen.
fn source_index(dst_i: u32, out_size: u32, in_size: u32, scale: f32, cubic: bool) -> f32 {
    if rp.align_corners != 0u {
        if out_size <= 1u {
            return 0.0;
        }
        return f32(dst_i) * f32(in_size - 1u) / f32(out_size - 1u);
    }
    let s = scale * (f32(dst_i) + 0.5) - 0.5;
    return select(max(s, 0.0), s, cubic);
}

@compute @workgroup_size(WG)
fn bilinear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= rp.planes * rp.rows * rp.out_w {
        return;
    }
    let at = band_pixel(i);
    let ox = at.x;
    let oy = at.y;
    let plane = at.z;
    let sy = source_index(oy, rp.out_h, rp.in_h, rp.scale_h, false);
    let sx = source_index(ox, rp.out_w, rp.in_w, rp.scale_w, false);
    let y0 = min(u32(sy), rp.in_h - 1u);
    let x0 = min(u32(sx), rp.in_w - 1u);
    let y1 = min(y0 + 1u, rp.in_h - 1u);
    let x1 = min(x0 + 1u, rp.in_w - 1u);
    let ly = sy - f32(y0);
    let lx = sx - f32(x0);
    let base = plane * rp.in_h * rp.in_w;
    let v00 = src[base + y0 * rp.in_w + x0];
    let v01 = src[base + y0 * rp.in_w + x1];
    let v10 = src[base + y1 * rp.in_w + x0];
    let v11 = src[base + y1 * rp.in_w + x1];
    dst[i] = (1.0 - ly) * ((1.0 - lx) * v00 + lx * v01) + ly * ((1.0 - lx) * v10 + lx * v11);
}

// jax.image.resize(method="bilinear") along one axis: the taps and weight sum
// of a triangle filter centred on the output pixel's source position,
// widened by the shrink factor when shrinking (antialiasing; enlarging stays
// plain bilinear), over the input pixels that exist. JAX normalises by that
// sum, which is what replaces clamping at the borders.
struct Taps {
    first: i32,
    last: i32,
    centre: f32,
    width: f32,
}

fn triangle_taps(dst_i: u32, in_size: u32, scale: f32) -> Taps {
    let centre = (f32(dst_i) + 0.5) * scale - 0.5;
    let width = max(scale, 1.0);
    let first = max(i32(ceil(centre - width)), 0);
    let last = min(i32(floor(centre + width)), i32(in_size) - 1);
    return Taps(first, last, centre, width);
}

fn triangle(t: Taps, i: i32) -> f32 {
    return max(0.0, 1.0 - abs(t.centre - f32(i)) / t.width);
}

@compute @workgroup_size(WG)
fn antialiased(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= rp.planes * rp.rows * rp.out_w {
        return;
    }
    let at = band_pixel(i);
    let ox = at.x;
    let oy = at.y;
    let plane = at.z;
    let ty = triangle_taps(oy, rp.in_h, rp.scale_h);
    let tx = triangle_taps(ox, rp.in_w, rp.scale_w);
    var wx_sum = 0.0;
    for (var c = tx.first; c <= tx.last; c++) {
        wx_sum += triangle(tx, c);
    }
    let base = plane * rp.in_h * rp.in_w;
    var acc = 0.0;
    var wy_sum = 0.0;
    for (var r = ty.first; r <= ty.last; r++) {
        let wy = triangle(ty, r);
        var row = 0.0;
        for (var c = tx.first; c <= tx.last; c++) {
            row += triangle(tx, c) * src[base + u32(r) * rp.in_w + u32(c)];
        }
        acc += wy * row;
        wy_sum += wy;
    }
    dst[i] = acc / (wy_sum * wx_sum);
}

// Keys' cubic convolution weights with A = -0.75 (ATen's upsample_bicubic2d).
fn cubic_weights(t: f32) -> vec4<f32> {
    let a = -0.75;
    let x0 = t + 1.0;
    let x1 = t;
    let x2 = 1.0 - t;
    let x3 = 2.0 - t;
    return vec4<f32>(
        ((a * x0 - 5.0 * a) * x0 + 8.0 * a) * x0 - 4.0 * a,
        ((a + 2.0) * x1 - (a + 3.0)) * x1 * x1 + 1.0,
        ((a + 2.0) * x2 - (a + 3.0)) * x2 * x2 + 1.0,
        ((a * x3 - 5.0 * a) * x3 + 8.0 * a) * x3 - 4.0 * a,
    );
}

@compute @workgroup_size(WG)
fn bicubic(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= rp.planes * rp.rows * rp.out_w {
        return;
    }
    let at = band_pixel(i);
    let ox = at.x;
    let oy = at.y;
    let plane = at.z;
    let sy = source_index(oy, rp.out_h, rp.in_h, rp.scale_h, true);
    let sx = source_index(ox, rp.out_w, rp.in_w, rp.scale_w, true);
    let fy = floor(sy);
    let fx = floor(sx);
    let wy = cubic_weights(sy - fy);
    let wx = cubic_weights(sx - fx);
    let base = plane * rp.in_h * rp.in_w;
    var acc = 0.0;
    for (var r = 0; r < 4; r++) {
        let yy = u32(clamp(i32(fy) - 1 + r, 0, i32(rp.in_h) - 1));
        var row = 0.0;
        for (var c = 0; c < 4; c++) {
            let xx = u32(clamp(i32(fx) - 1 + c, 0, i32(rp.in_w) - 1));
            row += wx[c] * src[base + yy * rp.in_w + xx];
        }
        acc += wy[r] * row;
    }
    dst[i] = acc;
}

// One tap of grid_sample: zero outside the image for 'zeros' padding.
fn tap(base: u32, y: i32, x: i32) -> f32 {
    if x < 0 || y < 0 || x >= i32(gp.in_w) || y >= i32(gp.in_h) {
        return 0.0;
    }
    return src[base + u32(y) * gp.in_w + u32(x)];
}

fn unnormalize(coord: f32, size: u32) -> f32 {
    var c: f32;
    if gp.align_corners != 0u {
        c = (coord + 1.0) * 0.5 * f32(size - 1u);
    } else {
        c = ((coord + 1.0) * f32(size) - 1.0) * 0.5;
    }
    if gp.padding == 1u {
        c = clamp(c, 0.0, f32(size - 1u));
    }
    return c;
}

// Output [n, c, points]: every channel sampled at every grid point.
@compute @workgroup_size(WG)
fn grid_sample(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= gp.n * gp.c * gp.points {
        return;
    }
    let pt = i % gp.points;
    let ch = (i / gp.points) % gp.c;
    let b = i / (gp.points * gp.c);
    let g = (b * gp.points + pt) * 2u;
    let x = unnormalize(grid[g], gp.in_w);
    let y = unnormalize(grid[g + 1u], gp.in_h);
    let x0 = floor(x);
    let y0 = floor(y);
    let lx = x - x0;
    let ly = y - y0;
    let xi = i32(x0);
    let yi = i32(y0);
    let base = (b * gp.c + ch) * gp.in_h * gp.in_w;
    sampled[i] = (1.0 - ly) * ((1.0 - lx) * tap(base, yi, xi) + lx * tap(base, yi, xi + 1))
        + ly * ((1.0 - lx) * tap(base, yi + 1, xi) + lx * tap(base, yi + 1, xi + 1));
}

// 2x2 average pooling, stride 2, floor mode: out [planes, in_h/2, in_w/2].
@compute @workgroup_size(WG)
fn avg_pool2(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= rp.planes * rp.out_h * rp.out_w {
        return;
    }
    let ox = i % rp.out_w;
    let oy = (i / rp.out_w) % rp.out_h;
    let plane = i / (rp.out_w * rp.out_h);
    let base = plane * rp.in_h * rp.in_w + 2u * oy * rp.in_w + 2u * ox;
    dst[i] = 0.25 * (src[base] + src[base + 1u] + src[base + rp.in_w] + src[base + rp.in_w + 1u]);
}

struct PointParams {
    batch: u32,
    frames: u32,
    h: u32,
    w: u32,
    // Channels / 4.
    c4: u32,
    points: u32,
    // 0 = zeros, 1 = border.
    padding: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> pp: PointParams;
@group(0) @binding(1) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> sampled4: array<vec4<f32>>;

fn clamp_border(v: f32, size: u32) -> f32 {
    return select(v, clamp(v, 0.0, f32(size - 1u)), pp.padding == 1u);
}

// Trilinear samples of a channels-last volume [B, T, H, W, C] at points
// [B, N, 3] given as (t, y, x) in cell-centre coordinates (what grid_sample
// with align_corners=False unnormalises to): out [B, N, C], 4 channels per
// invocation. With 'border' coordinates are clamped into the volume.
@compute @workgroup_size(WG)
fn sample_points(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= pp.batch * pp.points * pp.c4 {
        return;
    }
    let c = i % pp.c4;
    let pt = i / pp.c4;
    let b = pt / pp.points;
    let t = clamp_border(grid[pt * 3u], pp.frames);
    let y = clamp_border(grid[pt * 3u + 1u], pp.h);
    let x = clamp_border(grid[pt * 3u + 2u], pp.w);
    let f = floor(vec3<f32>(t, y, x));
    let l = vec3<f32>(t, y, x) - f;
    let t0 = i32(f.x);
    let y0 = i32(f.y);
    let x0 = i32(f.z);
    var acc = vec4<f32>();
    for (var k = 0; k < 8; k++) {
        let dt = k >> 2u;
        let dy = (k >> 1u) & 1;
        let dx = k & 1;
        let wt = select(1.0 - l.x, l.x, dt == 1);
        let wy = select(1.0 - l.y, l.y, dy == 1);
        let wx = select(1.0 - l.z, l.z, dx == 1);
        let weight = wt * wy * wx;
        if weight != 0.0 {
            let tt = t0 + dt;
            let yy = y0 + dy;
            let xx = x0 + dx;
            // Border: a zero-weight neighbour past the edge is never read.
            acc += weight * corner_at(b, tt, yy, xx, c);
        }
    }
    sampled4[i] = acc;
}

// One corner of the trilinear stencil: zero outside the volume.
fn corner_at(b: u32, t: i32, y: i32, x: i32, c: u32) -> vec4<f32> {
    if t < 0 || y < 0 || x < 0 || t >= i32(pp.frames) || y >= i32(pp.h) || x >= i32(pp.w) {
        return vec4<f32>();
    }
    let cell = ((b * pp.frames + u32(t)) * pp.h + u32(y)) * pp.w + u32(x);
    return volume[cell * pp.c4 + c];
}
