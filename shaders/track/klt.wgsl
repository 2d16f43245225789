// Pyramidal Lucas-Kanade (Bouguet's, as OpenCV's calcOpticalFlowPyrLK) and
// the Shi-Tomasi corner measure. The window samples are rounded as
// OpenCV's fixed-point code rounds them (14-bit bilinear weights, 5
// fractional bits of intensity); its float sums run in another order, so
// positions agree to about 1e-3 px, not bit for bit.
// Coordinates here are OpenCV's: (0, 0) is the top-left pixel's centre.
// Checked against OpenCV itself (tests/track/klt.rs, fixtures from
// tools/klt_fixtures.py) rather than a CPU twin.
//#include "track/klt_common.wgsl"


@group(0) @binding(1) var<storage, read> rgba: array<u32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst2: array<f32>;
// LK: the previous frame's level and derivatives, the next frame's level.
@group(0) @binding(5) var<storage, read> prev_img: array<f32>;
@group(0) @binding(6) var<storage, read> prev_dx: array<f32>;
@group(0) @binding(7) var<storage, read> prev_dy: array<f32>;
@group(0) @binding(8) var<storage, read> next_img: array<f32>;
// Per point: the point in the previous frame (level-0 pixels), the guess
// in the next (level-0 pixels, updated in place), status (1 tracking).
@group(0) @binding(9) var<storage, read> prev_pts: array<vec2<f32>>;
@group(0) @binding(10) var<storage, read_write> next_pts: array<vec2<f32>>;
@group(0) @binding(11) var<storage, read_write> status: array<u32>;


// OpenCV 5's RGB2GRAY: (9798 R + 19235 G + 3735 B + 16384) >> 15 (OpenCV 4
// used 14 bits, 4899/9617/1868, and differs on 0.3% of colours).
@compute @workgroup_size(WG)
fn grey(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height {
        return;
    }
    let w = rgba[i];
    let r = w & 0xffu;
    let g = (w >> 8u) & 0xffu;
    let b = (w >> 16u) & 0xffu;
    dst[i] = f32((9798u * r + 19235u * g + 3735u * b + 16384u) >> 15u);
}

// Source column c of a pyr_down invocation's 11 (reflect-101).
fn pyr_column(x0: i32, c: i32) -> u32 {
    return u32(reflect101(2 * x0 - 2 + c, i32(p.src_width)));
}

// cv::pyrDown: the 5x5 kernel (1 4 6 4 1)²/256 at even source pixels,
// reflect-101 borders, rounded to an integer as the uint8 result is. Four
// outputs of a row an invocation: they share 11 of the 20 source columns
// (llvmpipe pays a loop over the lanes for every storage load).
@compute @workgroup_size(WG)
fn pyr_down(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    let quads = (p.width + 3u) / 4u;
    if i >= quads * p.height {
        return;
    }
    let x0 = i32((i % quads) * 4u);
    let y = i32(i / quads);
    let k = array<f32, 5>(1.0, 4.0, 6.0, 4.0, 1.0);
    let sw = u32(p.src_width);
    let sh = i32(p.src_height);
//#unroll C 11
    let c{C} = pyr_column(x0, {C});
//#end
    var sum = vec4<f32>(0.0);
//#unroll D 5
    {
        let row = u32(reflect101(2 * y + {D} - 2, sh)) * sw;
        let s = array<f32, 11>(
            src[row + c0], src[row + c1], src[row + c2], src[row + c3], src[row + c4], src[row + c5],
            src[row + c6], src[row + c7], src[row + c8], src[row + c9], src[row + c10],
        );
        let e = vec4<f32>(s[0], s[2], s[4], s[6]);
        let o = vec4<f32>(s[1], s[3], s[5], s[7]);
        let e1 = vec4<f32>(s[2], s[4], s[6], s[8]);
        let o1 = vec4<f32>(s[3], s[5], s[7], s[9]);
        let e2 = vec4<f32>(s[4], s[6], s[8], s[10]);
        sum += k[{D}] * (e + 4.0 * o + 6.0 * e1 + 4.0 * o1 + e2);
    }
//#end
    let out = floor((sum + vec4<f32>(128.0)) / 256.0);
    let at = u32(y) * p.width + u32(x0);
    for (var j = 0u; j < 4u; j++) {
        if u32(x0) + j < p.width {
            dst[at + j] = out[j];
        }
    }
}

// 3x3 Scharr derivatives (3 10 3), reflect-101 inside the image, in
// OpenCV's units (about 32 x the intensity gradient). Four outputs of a
// row an invocation (they share 6 of the 12 columns they read).
@compute @workgroup_size(WG)
fn scharr(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    let quads = (p.width + 3u) / 4u;
    if i >= quads * p.height {
        return;
    }
    let w = i32(p.width);
    let h = i32(p.height);
    let x0 = i32((i % quads) * 4u);
    let y = i32(i / quads);
    let up = u32(reflect101(y - 1, h) * w);
    let mid = u32(y * w);
    let down = u32(reflect101(y + 1, h) * w);
//#unroll C 6
    let c{C} = u32(reflect101(x0 - 1 + {C}, w));
    let a{C} = src[up + c{C}];
    let b{C} = src[mid + c{C}];
    let d{C} = src[down + c{C}];
//#end
    // Columns x - 1, x, x + 1 of the four outputs.
    let al = vec4<f32>(a0, a1, a2, a3);
    let am = vec4<f32>(a1, a2, a3, a4);
    let ar = vec4<f32>(a2, a3, a4, a5);
    let bl = vec4<f32>(b0, b1, b2, b3);
    let br = vec4<f32>(b2, b3, b4, b5);
    let dl = vec4<f32>(d0, d1, d2, d3);
    let dm = vec4<f32>(d1, d2, d3, d4);
    let dr = vec4<f32>(d2, d3, d4, d5);
    let gx = 3.0 * (ar - al) + 10.0 * (br - bl) + 3.0 * (dr - dl);
    let gy = 3.0 * (dl - al) + 10.0 * (dm - am) + 3.0 * (dr - ar);
    let at = mid + u32(x0);
    for (var j = 0u; j < 4u; j++) {
        if u32(x0) + j < p.width {
            dst[at + j] = gx[j];
            dst2[at + j] = gy[j];
        }
    }
}


const PREV: u32 = 0u;
const NEXT: u32 = 1u;
const PREV_DX: u32 = 2u;
const PREV_DY: u32 = 3u;

// WGSL passes no storage pointers to functions: the buffer is chosen by a
// constant at each call site.
fn fetch(which: u32, at: u32) -> i32 {
    switch which {
        case 0u: { return i32(prev_img[at]); }
        case 1u: { return i32(next_img[at]); }
        case 2u: { return i32(prev_dx[at]); }
        default: { return i32(prev_dy[at]); }
    }
}


// Σ w·I of the four neighbours of (x0, y0): intensities reflect-101 beyond
// the image (OpenCV pads its pyramid so).
fn image_sum(which: u32, x0: i32, y0: i32, w4: vec4<i32>, w: i32, h: i32) -> i32 {
    let xa = reflect101(x0, w);
    let xb = reflect101(x0 + 1, w);
    let ya = reflect101(y0, h);
    let yb = reflect101(y0 + 1, h);
    return w4.x * fetch(which, u32(ya * w + xa)) + w4.y * fetch(which, u32(ya * w + xb))
        + w4.z * fetch(which, u32(yb * w + xa)) + w4.w * fetch(which, u32(yb * w + xb));
}

// Derivatives are 0 outside the image (OpenCV pads them with zeros).
fn deriv_at(which: u32, x: i32, y: i32, w: i32, h: i32) -> i32 {
    if x < 0 || y < 0 || x >= w || y >= h {
        return 0;
    }
    return fetch(which, u32(y * w + x));
}

fn deriv_sum(which: u32, x0: i32, y0: i32, w4: vec4<i32>, w: i32, h: i32) -> i32 {
    return w4.x * deriv_at(which, x0, y0, w, h) + w4.y * deriv_at(which, x0 + 1, y0, w, h)
        + w4.z * deriv_at(which, x0, y0 + 1, w, h) + w4.w * deriv_at(which, x0 + 1, y0 + 1, w, h);
}

// The previous frame's window sample k: intensity with 5 fractional bits
// and the two derivatives, rounded as OpenCV's integer code rounds them.
fn prev_sample(ip: vec2<i32>, x: i32, y: i32, w4: vec4<i32>, w: i32, h: i32) -> vec3<f32> {
    let ival = (image_sum(PREV, ip.x + x, ip.y + y, w4, w, h) + 256) >> 9u;
    let ix = (deriv_sum(PREV_DX, ip.x + x, ip.y + y, w4, w, h) + 8192) >> 14u;
    let iy = (deriv_sum(PREV_DY, ip.x + x, ip.y + y, w4, w, h) + 8192) >> 14u;
    return vec3<f32>(f32(ival), f32(ix), f32(iy));
}

// The window's previous-frame samples (intensity, x and y derivative),
// shared by the workgroup of a point: MAX_WINDOW² entries
// (src/track/klt/mod.rs), within the 16 KiB every adapter offers.
const MAX_PIXELS: u32 = 961u;
var<workgroup> window: array<vec4<f32>, MAX_PIXELS>;
// Per-lane partial sums (at most 32 lanes), their total, and the point's
// guess and status read once for the workgroup.
var<workgroup> partial: array<vec4<f32>, 32>;
var<workgroup> total: vec4<f32>;
var<workgroup> point_state: vec4<f32>;

// The sum over the workgroup of every lane's `v`, the same in every lane
// and uniform (so the solve's branches on it keep the barriers uniform).
fn workgroup_sum(v: vec4<f32>, lid: u32) -> vec4<f32> {
    partial[lid] = v;
    workgroupBarrier();
    if lid == 0u {
        var s = vec4<f32>(0.0);
        for (var k = 0u; k < WG; k++) {
            s += partial[k];
        }
        total = s;
    }
    return workgroupUniformLoad(&total);
}

// Samples window row `r` of the previous frame from the top-left integer
// position `at` into workgroup memory and returns its share of the Gram
// matrix (Ix², Ix·Iy, Iy²). Inside the image the row is walked left to
// right, loading only the two new right-hand neighbours of each buffer.
fn window_row(r: i32, at: vec2<i32>, w4: vec4<i32>, w: i32, h: i32, win: i32, inside: bool) -> vec4<f32> {
    var g = vec4<f32>(0.0);
    let base = u32(r * win);
    if inside {
        var k = u32((at.y + r) * w + at.x);
        let down = u32(w);
        var tl = vec3<i32>(i32(prev_img[k]), i32(prev_dx[k]), i32(prev_dy[k]));
        var bl = vec3<i32>(i32(prev_img[k + down]), i32(prev_dx[k + down]), i32(prev_dy[k + down]));
        for (var x = 0; x < win; x++) {
            let kr = k + 1u;
            let tr = vec3<i32>(i32(prev_img[kr]), i32(prev_dx[kr]), i32(prev_dy[kr]));
            let kb = kr + down;
            let br = vec3<i32>(i32(prev_img[kb]), i32(prev_dx[kb]), i32(prev_dy[kb]));
            let v = w4.x * tl + w4.y * tr + w4.z * bl + w4.w * br;
            let ival = (v.x + 256) >> 9u;
            let ix = (v.y + 8192) >> 14u;
            let iy = (v.z + 8192) >> 14u;
            let s = vec3<f32>(f32(ival), f32(ix), f32(iy));
            window[base + u32(x)] = vec4<f32>(s, 0.0);
            g += vec4<f32>(s.y * s.y, s.y * s.z, s.z * s.z, 0.0);
            tl = tr;
            bl = br;
            k = kr;
        }
    } else {
        for (var x = 0; x < win; x++) {
            let s = prev_sample(at, x, r, w4, w, h);
            window[base + u32(x)] = vec4<f32>(s, 0.0);
            g += vec4<f32>(s.y * s.y, s.y * s.z, s.z * s.z, 0.0);
        }
    }
    return g;
}

// Σ over window row `r` of (J - I)·(Ix, Iy), J the next frame sampled from
// the top-left integer position `at` with the weights `w4`. Inside the
// image the row is walked left to right, each step loading only the two
// new right-hand neighbours (the loads dominate on CPU adapters); near the
// border every sample reflects its coordinates as OpenCV's padding does.
fn mismatch_row(r: i32, at: vec2<i32>, w4: vec4<i32>, w: i32, h: i32, win: i32, inside: bool) -> vec2<f32> {
    var b = vec2<f32>(0.0);
    let base = u32(r * win);
    if inside {
        var k = u32((at.y + r) * w + at.x);
        let down = u32(w);
        var tl = i32(next_img[k]);
        var bl = i32(next_img[k + down]);
        for (var x = 0; x < win; x++) {
            let tr = i32(next_img[k + 1u]);
            let br = i32(next_img[k + down + 1u]);
            let jval = (w4.x * tl + w4.y * tr + w4.z * bl + w4.w * br + 256) >> 9u;
            let s = window[base + u32(x)];
            let diff = f32(jval) - s.x;
            b += diff * s.yz;
            tl = tr;
            bl = br;
            k += 1u;
        }
    } else {
        for (var x = 0; x < win; x++) {
            let jval = (image_sum(NEXT, at.x + x, at.y + r, w4, w, h) + 256) >> 9u;
            let s = window[base + u32(x)];
            b += (f32(jval) - s.x) * s.yz;
        }
    }
    return b;
}

// One pyramid level of the iterative solve, one workgroup per point (the
// host runs the levels coarse to fine). The lanes split the window by rows:
// each samples its rows of the previous frame once into workgroup memory,
// then every iteration samples the next frame along those rows, and the
// Gram matrix and mismatch vector are summed over the workgroup. Every
// branch of the solve depends only on those sums, so all lanes take it
// together.
@compute @workgroup_size(WG)
fn lk_level(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = wid.x + wid.y * nwg.x;
    // status and next_pts are read-write: their loads are not uniform, so
    // one lane reads them and the workgroup shares what it read.
    if lid == 0u {
        var state = vec4<f32>(0.0);
        if i < p.n && status[i] != 0u {
            state = vec4<f32>(next_pts[i], 1.0, 0.0);
        }
        point_state = state;
    }
    let state = workgroupUniformLoad(&point_state);
    if state.z == 0.0 {
        return;
    }
    let w = i32(p.width);
    let h = i32(p.height);
    let win = i32(p.win);
    let half = f32(p.win - 1u) * 0.5;
    let scale = 1.0 / f32(1u << p.level);
    let prev_pt = prev_pts[i] * scale - vec2<f32>(half);
    var next_pt = state.xy * scale - vec2<f32>(half);
    let ip = vec2<i32>(floor(prev_pt));
    if ip.x < -win || ip.x >= w || ip.y < -win || ip.y >= h {
        if p.last_level != 0u && lid == 0u {
            status[i] = 0u;
        }
        return;
    }
    let wp = weights(prev_pt - floor(prev_pt));
    let prev_inside = ip.x >= 0 && ip.y >= 0 && ip.x + win < w && ip.y + win < h;
    var g = vec4<f32>(0.0);
    for (var r = i32(lid); r < win; r += i32(WG)) {
        g += window_row(r, ip, wp, w, h, win, prev_inside);
    }
    let gram = workgroup_sum(g, lid) * FLT_SCALE;
    let a11 = gram.x;
    let a12 = gram.y;
    let a22 = gram.z;
    let det = a11 * a22 - a12 * a12;
    let min_eig = (a22 + a11 - sqrt((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12)) / (2.0 * f32(win * win));
    if min_eig < p.min_eig || det < 1.1920929e-7 {
        if p.last_level != 0u && lid == 0u {
            status[i] = 0u;
        }
        return;
    }
    let inv = 1.0 / det;
    var prev_delta = vec2<f32>(0.0);
    for (var j = 0u; j < p.iterations; j++) {
        let inext = vec2<i32>(floor(next_pt));
        if inext.x < -win || inext.x >= w || inext.y < -win || inext.y >= h {
            if p.last_level != 0u && lid == 0u {
                status[i] = 0u;
            }
            break;
        }
        let inside = inext.x >= 0 && inext.y >= 0 && inext.x + win < w && inext.y + win < h;
        let wn = weights(next_pt - floor(next_pt));
        var b = vec2<f32>(0.0);
        for (var r = i32(lid); r < win; r += i32(WG)) {
            b += mismatch_row(r, inext, wn, w, h, win, inside);
        }
        let mismatch = workgroup_sum(vec4<f32>(b, 0.0, 0.0), lid) * FLT_SCALE;
        let b1 = mismatch.x;
        let b2 = mismatch.y;
        let delta = vec2<f32>((a12 * b2 - a22 * b1) * inv, (a12 * b1 - a11 * b2) * inv);
        next_pt += delta;
        if lid == 0u {
            next_pts[i] = (next_pt + vec2<f32>(half)) / scale;
        }
        if dot(delta, delta) <= p.eps2 {
            break;
        }
        if j > 0u && abs(delta.x + prev_delta.x) < 0.01 && abs(delta.y + prev_delta.y) < 0.01 {
            if lid == 0u {
                next_pts[i] = (next_pt - 0.5 * delta + vec2<f32>(half)) / scale;
            }
            break;
        }
        prev_delta = delta;
    }
}

// cv::cornerMinEigenVal(blockSize 3, ksize 3): Sobel derivatives scaled by
// 1 / (4 · 3 · 255), their products summed over the 3x3 block (reflect-101),
// the smaller eigenvalue of [[a, b], [b, c]] / 2-scaled as OpenCV's.
@compute @workgroup_size(WG)
fn min_eigen(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.width * p.height {
        return;
    }
    let w = i32(p.width);
    let h = i32(p.height);
    let x0 = i32(i % p.width);
    let y0 = i32(i / p.width);
    let s = 1.0 / 3060.0;
    var cxx = 0.0;
    var cxy = 0.0;
    var cyy = 0.0;
    for (var by = -1; by <= 1; by++) {
        for (var bx = -1; bx <= 1; bx++) {
            let x = reflect101(x0 + bx, w);
            let y = reflect101(y0 + by, h);
            let xm = reflect101(x - 1, w);
            let xp = reflect101(x + 1, w);
            let ym = reflect101(y - 1, h);
            let yp = reflect101(y + 1, h);
            let dx = s * ((src[u32(ym * w + xp)] - src[u32(ym * w + xm)])
                + 2.0 * (src[u32(y * w + xp)] - src[u32(y * w + xm)])
                + (src[u32(yp * w + xp)] - src[u32(yp * w + xm)]));
            let dy = s * ((src[u32(yp * w + xm)] - src[u32(ym * w + xm)])
                + 2.0 * (src[u32(yp * w + x)] - src[u32(ym * w + x)])
                + (src[u32(yp * w + xp)] - src[u32(ym * w + xp)]));
            cxx += dx * dx;
            cxy += dx * dy;
            cyy += dy * dy;
        }
    }
    let a = 0.5 * cxx;
    let b = cxy;
    let c = 0.5 * cyy;
    dst[i] = (a + c) - sqrt((a - c) * (a - c) + b * b);
}
