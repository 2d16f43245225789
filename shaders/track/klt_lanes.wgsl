// The pyramidal Lucas-Kanade solve for CPU adapters (src/track/klt/mod.rs
// picks it there): one subgroup of 8 lanes per point, levels read from
// padded textures, the window held in named variables. It computes what
// lk_level in track/klt.wgsl computes, with the same rounding.
//
// On llvmpipe a storage or workgroup load is a loop over the SIMD lanes with
// a branch and a bounds check each (about 20 instructions a lane), so
// lk_level spends three quarters of its time in loads. A texel fetch is a
// vector gather instead; the padding removes the border path (every branch
// runs on a CPU adapter, masked); subgroupAdd sums the lanes without
// workgroup memory or barriers. Each lane's band of the window (ROWS rows
// of CHUNKS groups of four pixels) is written out by `//#unroll` and
// guarded by the override constants, so the compiler keeps exactly the
// band's pixels, in registers and stack slots rather than an indexed array
// (which llvmpipe would walk in memory). A band per lane rather than the
// whole window per lane keeps the unrolled code small: naga and lavapipe
// took seconds to compile a whole unrolled window.
//#include "track/klt_common.wgsl"

override WIN: u32 = 21u;
override CHUNKS: u32 = 6u;
// Window rows per lane: ceil(WIN / WG), at most 4 (MAX_WINDOW 31 over the
// 8 lanes of llvmpipe's subgroup).
override ROWS: u32 = 3u;
// Rows and columns of padding around every level in the textures, set by
// src/track/klt/mod.rs: at least the largest window on the left and top,
// and the window plus the reads past it (up to 32 + 15 bytes) on the right.
override PAD: i32 = 48;

// A level's intensities: texel (X, Y) holds the 16 bytes of padded pixels
// X..X+15 of padded row Y (reflect-101 beyond the image, as OpenCV pads its
// pyramid), four to a word, the first in the low byte.
@group(0) @binding(12) var prev_bytes_t: texture_2d<u32>;
@group(0) @binding(13) var prev_grads_t: texture_2d<u32>;
@group(0) @binding(14) var next_bytes_t: texture_2d<u32>;
@group(0) @binding(15) var<storage, read_write> texels: array<vec4<u32>>;
// What the texels are built from: a level's intensities and derivatives.
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(6) var<storage, read> prev_dx: array<f32>;
@group(0) @binding(7) var<storage, read> prev_dy: array<f32>;
// The solve's parameters for this level. They come from storage rather
// than the uniform block because lavapipe specialises a shader on the
// uniform values its branches and loops test ("inlinable uniforms"): it
// would re-optimise this large kernel at every level, for every image size.
struct LanesLevel {
    width: u32,
    height: u32,
    level: u32,
    last_level: u32,
    n: u32,
    iterations: u32,
    eps2: f32,
    min_eig: f32,
}
@group(0) @binding(16) var<storage, read> lv: LanesLevel;
// Per point: the point in the previous frame (level-0 pixels), the guess
// in the next (level-0 pixels, updated in place), status (1 tracking).
@group(0) @binding(9) var<storage, read> prev_pts: array<vec2<f32>>;
@group(0) @binding(10) var<storage, read_write> next_pts: array<vec2<f32>>;
@group(0) @binding(11) var<storage, read_write> status: array<u32>;

// Intensity of pixel x (reflect-101) of the level row starting at `row`.
fn src_byte(row: u32, x: i32) -> u32 {
    return u32(src[row + u32(reflect101(x, i32(p.width)))]);
}

// Bytes sh / 8 .. sh / 8 + 3 of the little-endian pair (lo, hi).
fn funnel(lo: u32, hi: u32, sh: u32) -> u32 {
    return (lo >> sh) | ((hi << (31u - sh)) << 1u);
}

// Builds the byte texture's texels (`p.stride` a row, a multiple of 16)
// from a level, 16 texels an invocation: they share 31 bytes, which are
// loaded once.
@compute @workgroup_size(WG)
fn pad_bytes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    let groups = p.stride / 16u;
    if i >= groups * (p.height + 2u * u32(PAD)) {
        return;
    }
    let row = u32(reflect101(i32(i / groups) - PAD, i32(p.height))) * p.width;
    let x0 = i32((i % groups) * 16u) - PAD;
//#unroll J 8
    let a{J} = src_byte(row, x0 + {J*4}) | (src_byte(row, x0 + {J*4} + 1) << 8u)
        | (src_byte(row, x0 + {J*4} + 2) << 16u) | (src_byte(row, x0 + {J*4} + 3) << 24u);
//#end
    let words = array<u32, 9>(a0, a1, a2, a3, a4, a5, a6, a7, 0u);
    let base = (i / groups) * p.stride + (i % groups) * 16u;
//#unroll T 16
    texels[base + {T}] = vec4<u32>(
        funnel(words[{T/4}], words[{T/4} + 1], 8u * {T%4}),
        funnel(words[{T/4} + 1], words[{T/4} + 2], 8u * {T%4}),
        funnel(words[{T/4} + 2], words[{T/4} + 3], 8u * {T%4}),
        funnel(words[{T/4} + 3], words[{T/4} + 4], 8u * {T%4}),
    );
//#end
}

// Derivative pair of pixel (x, y), zero outside the level.
fn grad_pair(x: i32, y: i32) -> u32 {
    if x < 0 || y < 0 || x >= i32(p.width) || y >= i32(p.height) {
        return 0u;
    }
    let at = u32(y) * p.width + u32(x);
    return (u32(i32(prev_dx[at])) & 0xffffu) | (u32(i32(prev_dy[at])) << 16u);
}

// Builds the derivative texture's texels from a level, 4 texels an
// invocation (they share 7 pairs).
@compute @workgroup_size(WG)
fn pad_grads(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    let groups = p.stride / 4u;
    if i >= groups * (p.height + 2u * u32(PAD)) {
        return;
    }
    let y = i32(i / groups) - PAD;
    let x0 = i32((i % groups) * 4u) - PAD;
//#unroll K 7
    let g{K} = grad_pair(x0 + {K}, y);
//#end
    let base = (i / groups) * p.stride + (i % groups) * 4u;
    texels[base] = vec4<u32>(g0, g1, g2, g3);
    texels[base + 1u] = vec4<u32>(g1, g2, g3, g4);
    texels[base + 2u] = vec4<u32>(g2, g3, g4, g5);
    texels[base + 3u] = vec4<u32>(g3, g4, g5, g6);
}

fn bytes4(v: u32) -> vec4<i32> {
    return vec4<i32>((vec4<u32>(v) >> vec4<u32>(0u, 8u, 16u, 24u)) & vec4<u32>(0xffu));
}

// The right-hand neighbours of four pixels: their last three and the first
// of the next four (`next`, a word of bytes or a derivative pair's half).
fn shifted(cur: vec4<i32>, next: i32) -> vec4<i32> {
    return vec4<i32>(cur.yzw, next);
}

fn grads_x(g: vec4<u32>) -> vec4<i32> {
    return (vec4<i32>(g) << vec4<u32>(16u)) >> vec4<u32>(16u);
}

fn grads_y(g: vec4<u32>) -> vec4<i32> {
    return vec4<i32>(g) >> vec4<u32>(16u);
}

// The 48 intensities of a byte texture's row y from padded pixel x on, as
// 12 words (three texels; the third is fetched only where CHUNKS needs it,
// since unused results are dropped by the compiler).
fn row_words(t: texture_2d<u32>, x: i32, y: i32) -> array<u32, 12> {
    let b0 = textureLoad(t, vec2<i32>(x, y), 0);
    let b1 = textureLoad(t, vec2<i32>(x + 16, y), 0);
    let b2 = textureLoad(t, vec2<i32>(x + 32, y), 0);
    return array<u32, 12>(b0.x, b0.y, b0.z, b0.w, b1.x, b1.y, b1.z, b1.w, b2.x, b2.y, b2.z, b2.w);
}

// Which of a chunk's four pixels lie inside the window.
fn in_window(chunk: u32) -> vec4<bool> {
    return vec4<u32>(4u * chunk) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(WIN);
}

// One pyramid level of the iterative solve (the host runs the levels coarse
// to fine), one point per workgroup of WG lanes, which is one subgroup:
// lane l takes the band of ROWS window rows from l * ROWS, and the
// subgroup sums the Gram matrix and the mismatch (no workgroup memory, no
// barrier). Image row R of a band combines with row R - 1 into the band's
// window row R - 1, so each row is fetched once: its top-tap part waits in
// a{c} for the next row's bottom-tap part. The derivatives of window row
// R - 1 live in gx/gy{8R + c}, its Σ I·(Ix, Iy) in ig{R}.
@compute @workgroup_size(WG)
fn lk_lanes(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lane: u32,
) {
    let i = wid.x + wid.y * nwg.x;
    let lp = lv;
    if i >= lp.n || status[i] == 0u {
        return;
    }
    let w = i32(lp.width);
    let h = i32(lp.height);
    let win = i32(WIN);
    let half = f32(WIN - 1u) * 0.5;
    let scale = 1.0 / f32(1u << lp.level);
    let prev_pt = prev_pts[i] * scale - vec2<f32>(half);
    var next_pt = next_pts[i] * scale - vec2<f32>(half);
    let ip = vec2<i32>(floor(prev_pt));
    if ip.x < -win || ip.x >= w || ip.y < -win || ip.y >= h {
        if lp.last_level != 0u && lane == 0u {
            status[i] = 0u;
        }
        return;
    }
    let wp = weights(prev_pt - floor(prev_pt));
    // This lane's first window row, and which of its ROWS rows are inside
    // the window (a band past the last row holds zeros and adds nothing).
    let first = i32(lane * ROWS);
    let px = ip.x + PAD;
    let py = ip.y + PAD + first;
//#unroll C 8
    var a{C} = vec4<i32>(0);
    var ax{C} = vec4<i32>(0);
    var ay{C} = vec4<i32>(0);
//#end
//#unroll K 40
    var gx{K} = vec4<i32>(0);
    var gy{K} = vec4<i32>(0);
//#end
//#unroll R 5
    var ig{R} = vec2<i32>(0);
//#end
    var words = array<u32, 12>();
    var pairs = vec4<u32>(0u);
    var gram = vec3<f32>(0.0);
    var row_ig = vec2<i32>(0);
    // The previous frame's window: intensities and derivatives rounded as
    // OpenCV's integer code rounds them (5 fractional bits, integers).
//#unroll K 40
    if {K/8} <= ROWS && {K%8} < CHUNKS {
        if {K%8} == 0 {
            let y = py + {K/8};
            words = row_words(prev_bytes_t, px, y);
            pairs = textureLoad(prev_grads_t, vec2<i32>(px, y), 0);
        }
        let t = bytes4(words[{K%8}]);
        let tn = shifted(t, i32(words[{K%8} + 1] & 0xffu));
        let g = pairs;
        let gn = textureLoad(prev_grads_t, vec2<i32>(px + 4 * ({K%8} + 1), py + {K/8}), 0);
        pairs = gn;
        let tx = grads_x(g);
        let txn = shifted(tx, grads_x(gn).x);
        let ty = grads_y(g);
        let tyn = shifted(ty, grads_y(gn).x);
        if {K/8} >= 1 {
            let ival = (a{K%8} + wp.z * t + wp.w * tn + vec4<i32>(256)) >> vec4<u32>(9u);
            let inside = in_window({K%8}) & vec4<bool>(first + {K/8} - 1 < win);
            let zero = vec4<i32>(0);
            let ix = select(zero, (ax{K%8} + wp.z * tx + wp.w * txn + vec4<i32>(8192)) >> vec4<u32>(14u), inside);
            let iy = select(zero, (ay{K%8} + wp.z * ty + wp.w * tyn + vec4<i32>(8192)) >> vec4<u32>(14u), inside);
            gx{K} = ix;
            gy{K} = iy;
            let fx = vec4<f32>(ix);
            let fy = vec4<f32>(iy);
            gram += vec3<f32>(dot(fx, fx), dot(fx, fy), dot(fy, fy));
            row_ig += vec2<i32>(dot(ival, ix), dot(ival, iy));
            if {K%8} == CHUNKS - 1u {
                ig{K/8} = row_ig;
                row_ig = vec2<i32>(0);
            }
        }
        a{K%8} = wp.x * t + wp.y * tn;
        ax{K%8} = wp.x * tx + wp.y * txn;
        ay{K%8} = wp.x * ty + wp.y * tyn;
    }
//#end
    let g3 = subgroupAdd(gram) * FLT_SCALE;
    let a11 = g3.x;
    let a12 = g3.y;
    let a22 = g3.z;
    let det = a11 * a22 - a12 * a12;
    let min_eig = (a22 + a11 - sqrt((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12)) / (2.0 * f32(win * win));
    if min_eig < lp.min_eig || det < 1.1920929e-7 {
        if lp.last_level != 0u && lane == 0u {
            status[i] = 0u;
        }
        return;
    }
    let inv = 1.0 / det;
    var prev_delta = vec2<f32>(0.0);
    for (var j = 0u; j < lp.iterations; j++) {
        let inext = vec2<i32>(floor(next_pt));
        if inext.x < -win || inext.x >= w || inext.y < -win || inext.y >= h {
            if lp.last_level != 0u && lane == 0u {
                status[i] = 0u;
            }
            break;
        }
        let wn = weights(next_pt - floor(next_pt));
        let nx = inext.x + PAD;
        let ny = inext.y + PAD + first;
        // Σ (J - I)·(Ix, Iy) as Σ J·(Ix, Iy) less Σ I·(Ix, Iy), row by row
        // in integers (as OpenCV's SIMD path sums; exact under i32
        // wrap-around while a row's own sum fits, which 32 pixels of
        // 8160 · 4080 do), the rows and the lanes in f32.
        var mismatch = vec2<f32>(0.0);
        var row = vec2<i32>(0);
//#unroll K 40
        if {K/8} <= ROWS && {K%8} < CHUNKS {
            if {K%8} == 0 {
                let y = ny + {K/8};
                words = row_words(next_bytes_t, nx, y);
            }
            let t = bytes4(words[{K%8}]);
            let tn = shifted(t, i32(words[{K%8} + 1] & 0xffu));
            if {K/8} >= 1 {
                let jv = (a{K%8} + wn.z * t + wn.w * tn + vec4<i32>(256)) >> vec4<u32>(9u);
                row += vec2<i32>(dot(jv, gx{K}), dot(jv, gy{K}));
                if {K%8} == CHUNKS - 1u {
                    mismatch += vec2<f32>(row - ig{K/8});
                    row = vec2<i32>(0);
                }
            }
            a{K%8} = wn.x * t + wn.y * tn;
        }
//#end
        let m = subgroupAdd(mismatch) * FLT_SCALE;
        let b1 = m.x;
        let b2 = m.y;
        let delta = vec2<f32>((a12 * b2 - a22 * b1) * inv, (a12 * b1 - a11 * b2) * inv);
        next_pt += delta;
        if lane == 0u {
            next_pts[i] = (next_pt + vec2<f32>(half)) / scale;
        }
        if dot(delta, delta) <= lp.eps2 {
            break;
        }
        if j > 0u && abs(delta.x + prev_delta.x) < 0.01 && abs(delta.y + prev_delta.y) < 0.01 {
            if lane == 0u {
                next_pts[i] = (next_pt - 0.5 * delta + vec2<f32>(half)) / scale;
            }
            break;
        }
        prev_delta = delta;
    }
}
