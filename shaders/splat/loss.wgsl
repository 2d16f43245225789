// The photometric loss (1 - λ) L1 + λ (1 - SSIM), as INRIA's train.py
// computes it (11x11 Gaussian window, σ = 1.5, zero padding, C1 = 0.01²,
// C2 = 0.03², mean over pixels and channels), and its gradient, in four
// separable passes: blur the five moments horizontally, then vertically and
// form SSIM with its partial derivatives per pixel; blur those partials
// (the window is symmetric, so the adjoint of the blur is the blur), then
// combine them with the pixel values:
//   dSSIM_p/dx_q = w(p - q) (A_p + 2 x_q B_p + y_q C_p),
//   A = ∂S/∂μx - 2 μx ∂S/∂σx² - μy ∂S/∂σxy, B = ∂S/∂σx², C = ∂S/∂σxy.
// CPU twin: src/splat/loss.rs. Targets are RGBA8 words (4x less memory).
//#include "common/grid.wgsl"

override WG: u32 = 256u;
const RADIUS: i32 = 5;
const C1: f32 = 0.0001;
const C2: f32 = 0.0009;

struct LossParams {
    width: u32,
    height: u32,
    // λ of the SSIM term, and 1 / (pixels * 3).
    lambda: f32,
    inv_count: f32,
    // The Gaussian window's 11 normalised taps.
    taps: array<vec4<f32>, 3>,
}

@group(0) @binding(0) var<uniform> p: LossParams;
@group(0) @binding(1) var<storage, read> rendered: array<f32>;
@group(0) @binding(2) var<storage, read> target_rgba: array<u32>;
@group(0) @binding(3) var<storage, read_write> moments_h: array<f32>;
@group(0) @binding(4) var<storage, read_write> partials: array<f32>;
@group(0) @binding(5) var<storage, read_write> loss_map: array<f32>;
@group(0) @binding(6) var<storage, read_write> partials_h: array<f32>;
@group(0) @binding(7) var<storage, read_write> v_image: array<f32>;

fn tap(k: i32) -> f32 {
    let i = u32(k + RADIUS);
    return p.taps[i / 4u][i % 4u];
}

fn target_at(pix: u32, c: u32) -> f32 {
    return unpack4x8unorm(target_rgba[pix])[c];
}

// One invocation per (pixel, channel); index = pix * 3 + c.
@compute @workgroup_size(WG)
fn ssim_h(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height * 3u {
        return;
    }
    let pix = i / 3u;
    let c = i % 3u;
    let x0 = i32(pix % p.width);
    let row = pix - pix % p.width;
    var m = array<f32, 5>(0.0, 0.0, 0.0, 0.0, 0.0);
    for (var k = -RADIUS; k <= RADIUS; k++) {
        let x = x0 + k;
        if x < 0 || x >= i32(p.width) {
            continue;
        }
        let q = row + u32(x);
        let a = rendered[3u * q + c];
        let b = target_at(q, c);
        let w = tap(k);
        m[0] += w * a;
        m[1] += w * b;
        m[2] += w * a * a;
        m[3] += w * b * b;
        m[4] += w * a * b;
    }
    for (var k = 0u; k < 5u; k++) {
        moments_h[5u * i + k] = m[k];
    }
}

@compute @workgroup_size(WG)
fn ssim_v(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height * 3u {
        return;
    }
    let pix = i / 3u;
    let c = i % 3u;
    let y0 = i32(pix / p.width);
    let col = pix % p.width;
    var m = array<f32, 5>(0.0, 0.0, 0.0, 0.0, 0.0);
    for (var k = -RADIUS; k <= RADIUS; k++) {
        let y = y0 + k;
        if y < 0 || y >= i32(p.height) {
            continue;
        }
        let j = (u32(y) * p.width + col) * 3u + c;
        let w = tap(k);
        for (var q = 0u; q < 5u; q++) {
            m[q] += w * moments_h[5u * j + q];
        }
    }
    let mx = m[0];
    let my = m[1];
    let sxx = m[2] - mx * mx;
    let syy = m[3] - my * my;
    let sxy = m[4] - mx * my;
    let n1 = 2.0 * mx * my + C1;
    let n2 = 2.0 * sxy + C2;
    let d1 = mx * mx + my * my + C1;
    let d2 = sxx + syy + C2;
    let s = n1 * n2 / (d1 * d2);
    let ds_dmx = 2.0 * my * n2 / (d1 * d2) - s * 2.0 * mx / d1;
    let ds_dsxx = -s / d2;
    let ds_dsxy = 2.0 * n1 / (d1 * d2);
    partials[3u * i] = ds_dmx - 2.0 * mx * ds_dsxx - my * ds_dsxy;
    partials[3u * i + 1u] = ds_dsxx;
    partials[3u * i + 2u] = ds_dsxy;
    let x = rendered[3u * pix + c];
    loss_map[i] = (1.0 - p.lambda) * abs(x - target_at(pix, c)) + p.lambda * (1.0 - s);
}

@compute @workgroup_size(WG)
fn ssim_grad_h(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height * 3u {
        return;
    }
    let pix = i / 3u;
    let c = i % 3u;
    let x0 = i32(pix % p.width);
    let row = pix - pix % p.width;
    var g = vec3<f32>(0.0);
    for (var k = -RADIUS; k <= RADIUS; k++) {
        let x = x0 + k;
        if x < 0 || x >= i32(p.width) {
            continue;
        }
        let j = (row + u32(x)) * 3u + c;
        g += tap(k) * vec3<f32>(partials[3u * j], partials[3u * j + 1u], partials[3u * j + 2u]);
    }
    partials_h[3u * i] = g.x;
    partials_h[3u * i + 1u] = g.y;
    partials_h[3u * i + 2u] = g.z;
}

// Writes d(loss)/d(rgb) into v_image (5 floats per pixel: rgb, depth,
// alpha; the last two are left to other losses).
@compute @workgroup_size(WG)
fn ssim_grad_v(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height * 3u {
        return;
    }
    let pix = i / 3u;
    let c = i % 3u;
    let y0 = i32(pix / p.width);
    let col = pix % p.width;
    var g = vec3<f32>(0.0);
    for (var k = -RADIUS; k <= RADIUS; k++) {
        let y = y0 + k;
        if y < 0 || y >= i32(p.height) {
            continue;
        }
        let j = (u32(y) * p.width + col) * 3u + c;
        g += tap(k) * vec3<f32>(partials_h[3u * j], partials_h[3u * j + 1u], partials_h[3u * j + 2u]);
    }
    let x = rendered[3u * pix + c];
    let y = target_at(pix, c);
    let d_ssim = g.x + 2.0 * x * g.y + y * g.z;
    let d_l1 = sign(x - y);
    v_image[5u * pix + c] = p.inv_count * ((1.0 - p.lambda) * d_l1 - p.lambda * d_ssim);
}
