// loss.wgsl laid out for CPU adapters (SsimLayout::Runs): the same four
// separable passes, each invocation blurring a run of 8 neighbours along
// its pass (a row segment, or a column segment) of one channel instead of
// one pixel. llvmpipe turns every storage load into a scalar loop over its
// 8 lanes, and a per-pixel blur loads its 11 taps for every output; here
// the 18 inputs a run's 8 outputs share are loaded once, as five vec4 held
// in registers (no array, so no scratch memory), and each tap is a swizzle
// of them: about a quarter of the loads. Same taps, same order, same zero
// padding, so the two layouts agree but for the rounding of w·(a·a)
// against (w·a)·a. CPU twin: src/splat/loss.rs::PhotometricLoss::reference.
//#include "common/grid.wgsl"

override WG: u32 = 64u;
const RUN: u32 = 8u;
const C1: f32 = 0.0001;
const C2: f32 = 0.0009;

struct LossParams {
    width: u32,
    height: u32,
    lambda: f32,
    inv_count: f32,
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

// The 20 values from 5 before a run's start, four to a vector (its 8
// outputs read the first 18).
struct Window {
    v0: vec4<f32>,
    v1: vec4<f32>,
    v2: vec4<f32>,
    v3: vec4<f32>,
    v4: vec4<f32>,
}

// A run's 8 outputs, four to a vector.
struct Run {
    lo: vec4<f32>,
    hi: vec4<f32>,
}

// Values o .. o + 3 of the window.
fn shifted(w: Window, o: u32) -> vec4<f32> {
    switch o {
        case 0u: { return w.v0; }
        case 1u: { return vec4<f32>(w.v0.yzw, w.v1.x); }
        case 2u: { return vec4<f32>(w.v0.zw, w.v1.xy); }
        case 3u: { return vec4<f32>(w.v0.w, w.v1.xyz); }
        case 4u: { return w.v1; }
        case 5u: { return vec4<f32>(w.v1.yzw, w.v2.x); }
        case 6u: { return vec4<f32>(w.v1.zw, w.v2.xy); }
        case 7u: { return vec4<f32>(w.v1.w, w.v2.xyz); }
        case 8u: { return w.v2; }
        case 9u: { return vec4<f32>(w.v2.yzw, w.v3.x); }
        case 10u: { return vec4<f32>(w.v2.zw, w.v3.xy); }
        case 11u: { return vec4<f32>(w.v2.w, w.v3.xyz); }
        case 12u: { return w.v3; }
        case 13u: { return vec4<f32>(w.v3.yzw, w.v4.x); }
        default: { return vec4<f32>(w.v3.zw, w.v4.xy); }
    }
}

// The 11-tap Gaussian over the window: output j of the run is the sum of
// tap o times value j + o, for o = 0 .. 10 in order (loss.wgsl's k = o - 5).
fn blur(w: Window) -> Run {
    var lo = vec4<f32>(0.0);
    var hi = vec4<f32>(0.0);
    for (var o = 0u; o < 11u; o++) {
        let t = p.taps[o / 4u][o % 4u];
        lo += t * shifted(w, o);
        hi += t * shifted(w, o + 4u);
    }
    return Run(lo, hi);
}

fn times(a: Window, b: Window) -> Window {
    return Window(a.v0 * b.v0, a.v1 * b.v1, a.v2 * b.v2, a.v3 * b.v3, a.v4 * b.v4);
}

// Which run an invocation takes: `lines` lines of `len` values, 3 channels.
struct Place {
    line: u32,
    start: u32,
    c: u32,
    ok: bool,
}

fn place(i: u32, len: u32, lines: u32) -> Place {
    let runs = (len + RUN - 1u) / RUN;
    let c = i % 3u;
    let r = i / 3u;
    return Place(r / runs, (r % runs) * RUN, c, i < runs * lines * 3u);
}

// Pixel index of position t along a row (`horizontal`) or column `line`.
fn pixel(line: u32, t: u32, horizontal: bool) -> u32 {
    return select(t * p.width + line, line * p.width + t, horizontal);
}

fn inside(t: i32, horizontal: bool) -> bool {
    return t >= 0 && t < i32(select(p.height, p.width, horizontal));
}

fn rendered_at(line: u32, t: i32, c: u32, horizontal: bool) -> f32 {
    if !inside(t, horizontal) {
        return 0.0;
    }
    return rendered[3u * pixel(line, u32(t), horizontal) + c];
}

fn target_at(line: u32, t: i32, c: u32, horizontal: bool) -> f32 {
    if !inside(t, horizontal) {
        return 0.0;
    }
    return unpack4x8unorm(target_rgba[pixel(line, u32(t), horizontal)])[c];
}

// Element k of entry (pixel, c) of the moments (5 floats an entry) and
// the partials (3), at position t along a column or row; zero outside.
fn moment_at(line: u32, t: i32, c: u32, k: u32) -> f32 {
    if !inside(t, false) {
        return 0.0;
    }
    return moments_h[5u * (3u * pixel(line, u32(t), false) + c) + k];
}

fn partial_at(line: u32, t: i32, c: u32, k: u32) -> f32 {
    if !inside(t, true) {
        return 0.0;
    }
    return partials[3u * (3u * pixel(line, u32(t), true) + c) + k];
}

fn partial_h_at(line: u32, t: i32, c: u32, k: u32) -> f32 {
    if !inside(t, false) {
        return 0.0;
    }
    return partials_h[3u * (3u * pixel(line, u32(t), false) + c) + k];
}

// The window of a run from each buffer. One function per buffer, not one
// with a switch: an entry point may reference only the buffers its launch
// binds.
fn rendered_window(q: Place, horizontal: bool) -> Window {
    let s = i32(q.start) - 5;
//#unroll V 4
    let v{V} = vec4<f32>(rendered_at(q.line, s + {V*4}, q.c, horizontal), rendered_at(q.line, s + {V*4} + 1, q.c, horizontal),
        rendered_at(q.line, s + {V*4} + 2, q.c, horizontal), rendered_at(q.line, s + {V*4} + 3, q.c, horizontal));
//#end
    return Window(v0, v1, v2, v3, vec4<f32>(rendered_at(q.line, s + 16, q.c, horizontal), rendered_at(q.line, s + 17, q.c, horizontal), 0.0, 0.0));
}

fn target_window(q: Place, horizontal: bool) -> Window {
    let s = i32(q.start) - 5;
//#unroll V 4
    let v{V} = vec4<f32>(target_at(q.line, s + {V*4}, q.c, horizontal), target_at(q.line, s + {V*4} + 1, q.c, horizontal),
        target_at(q.line, s + {V*4} + 2, q.c, horizontal), target_at(q.line, s + {V*4} + 3, q.c, horizontal));
//#end
    return Window(v0, v1, v2, v3, vec4<f32>(target_at(q.line, s + 16, q.c, horizontal), target_at(q.line, s + 17, q.c, horizontal), 0.0, 0.0));
}

fn moment_window(q: Place, k: u32) -> Window {
    let s = i32(q.start) - 5;
//#unroll V 4
    let v{V} = vec4<f32>(moment_at(q.line, s + {V*4}, q.c, k), moment_at(q.line, s + {V*4} + 1, q.c, k),
        moment_at(q.line, s + {V*4} + 2, q.c, k), moment_at(q.line, s + {V*4} + 3, q.c, k));
//#end
    return Window(v0, v1, v2, v3, vec4<f32>(moment_at(q.line, s + 16, q.c, k), moment_at(q.line, s + 17, q.c, k), 0.0, 0.0));
}

fn partial_window(q: Place, k: u32) -> Window {
    let s = i32(q.start) - 5;
//#unroll V 4
    let v{V} = vec4<f32>(partial_at(q.line, s + {V*4}, q.c, k), partial_at(q.line, s + {V*4} + 1, q.c, k),
        partial_at(q.line, s + {V*4} + 2, q.c, k), partial_at(q.line, s + {V*4} + 3, q.c, k));
//#end
    return Window(v0, v1, v2, v3, vec4<f32>(partial_at(q.line, s + 16, q.c, k), partial_at(q.line, s + 17, q.c, k), 0.0, 0.0));
}

fn partial_h_window(q: Place, k: u32) -> Window {
    let s = i32(q.start) - 5;
//#unroll V 4
    let v{V} = vec4<f32>(partial_h_at(q.line, s + {V*4}, q.c, k), partial_h_at(q.line, s + {V*4} + 1, q.c, k),
        partial_h_at(q.line, s + {V*4} + 2, q.c, k), partial_h_at(q.line, s + {V*4} + 3, q.c, k));
//#end
    return Window(v0, v1, v2, v3, vec4<f32>(partial_h_at(q.line, s + 16, q.c, k), partial_h_at(q.line, s + 17, q.c, k), 0.0, 0.0));
}

// Component j of a run.
fn at(r: Run, j: u32) -> f32 {
    let v = select(r.hi, r.lo, j < 4u);
    switch j % 4u {
        case 0u: { return v.x; }
        case 1u: { return v.y; }
        case 2u: { return v.z; }
        default: { return v.w; }
    }
}

// One invocation per (row segment of 8, channel): the five moments blurred
// along the row.
@compute @workgroup_size(WG)
fn ssim_h(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = place(linear_id(gid, nwg, WG), p.width, p.height);
    if !q.ok {
        return;
    }
    let a = rendered_window(q, true);
    let b = target_window(q, true);
    let ma = blur(a);
    let mb = blur(b);
    let aa = blur(times(a, a));
    let bb = blur(times(b, b));
    let ab = blur(times(a, b));
    for (var j = 0u; j < RUN; j++) {
        let x = q.start + j;
        if x >= p.width {
            break;
        }
        let e = 5u * (3u * (q.line * p.width + x) + q.c);
        moments_h[e] = at(ma, j);
        moments_h[e + 1u] = at(mb, j);
        moments_h[e + 2u] = at(aa, j);
        moments_h[e + 3u] = at(bb, j);
        moments_h[e + 4u] = at(ab, j);
    }
}

// One invocation per (column segment of 8, channel): the moments blurred
// down the column, SSIM, its partials and the loss terms.
@compute @workgroup_size(WG)
fn ssim_v(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = place(linear_id(gid, nwg, WG), p.height, p.width);
    if !q.ok {
        return;
    }
    let m0 = blur(moment_window(q, 0u));
    let m1 = blur(moment_window(q, 1u));
    let m2 = blur(moment_window(q, 2u));
    let m3 = blur(moment_window(q, 3u));
    let m4 = blur(moment_window(q, 4u));
    for (var j = 0u; j < RUN; j++) {
        let y = q.start + j;
        if y >= p.height {
            break;
        }
        let mx = at(m0, j);
        let my = at(m1, j);
        let sxx = at(m2, j) - mx * mx;
        let syy = at(m3, j) - my * my;
        let sxy = at(m4, j) - mx * my;
        let n1 = 2.0 * mx * my + C1;
        let n2 = 2.0 * sxy + C2;
        let d1 = mx * mx + my * my + C1;
        let d2 = sxx + syy + C2;
        let s = n1 * n2 / (d1 * d2);
        let ds_dmx = 2.0 * my * n2 / (d1 * d2) - s * 2.0 * mx / d1;
        let ds_dsxx = -s / d2;
        let ds_dsxy = 2.0 * n1 / (d1 * d2);
        let pix = y * p.width + q.line;
        let i = 3u * pix + q.c;
        partials[3u * i] = ds_dmx - 2.0 * mx * ds_dsxx - my * ds_dsxy;
        partials[3u * i + 1u] = ds_dsxx;
        partials[3u * i + 2u] = ds_dsxy;
        let x = rendered[i];
        let t = unpack4x8unorm(target_rgba[pix])[q.c];
        loss_map[i] = (1.0 - p.lambda) * abs(x - t) + p.lambda * (1.0 - s);
    }
}

// The partials blurred along the rows (the blur is its own adjoint).
@compute @workgroup_size(WG)
fn ssim_grad_h(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = place(linear_id(gid, nwg, WG), p.width, p.height);
    if !q.ok {
        return;
    }
    let g0 = blur(partial_window(q, 0u));
    let g1 = blur(partial_window(q, 1u));
    let g2 = blur(partial_window(q, 2u));
    for (var j = 0u; j < RUN; j++) {
        let x = q.start + j;
        if x >= p.width {
            break;
        }
        let i = 3u * (q.line * p.width + x) + q.c;
        partials_h[3u * i] = at(g0, j);
        partials_h[3u * i + 1u] = at(g1, j);
        partials_h[3u * i + 2u] = at(g2, j);
    }
}

// Then down the columns, combined with the pixel values into d(loss)/d(rgb)
// (v_image's depth and alpha slots are left to other losses).
@compute @workgroup_size(WG)
fn ssim_grad_v(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = place(linear_id(gid, nwg, WG), p.height, p.width);
    if !q.ok {
        return;
    }
    let g0 = blur(partial_h_window(q, 0u));
    let g1 = blur(partial_h_window(q, 1u));
    let g2 = blur(partial_h_window(q, 2u));
    for (var j = 0u; j < RUN; j++) {
        let y = q.start + j;
        if y >= p.height {
            break;
        }
        let pix = y * p.width + q.line;
        let x = rendered[3u * pix + q.c];
        let t = unpack4x8unorm(target_rgba[pix])[q.c];
        let d_ssim = at(g0, j) + 2.0 * x * at(g1, j) + t * at(g2, j);
        let d_l1 = sign(x - t);
        v_image[5u * pix + q.c] = p.inv_count * ((1.0 - p.lambda) * d_l1 - p.lambda * d_ssim);
    }
}
