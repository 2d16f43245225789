// Direct convolutions, NCHW, PyTorch weight layouts:
//   conv2d            weight [Cout, Cin/groups, KH, KW]
//   conv_transpose2d  weight [Cin, Cout, KH, KW] (groups = 1)
//   conv1d_depthwise  weight [C, 1, K] over x [N, C, T]
//#include "common/grid.wgsl"
// conv2d gives each invocation 4 output channels of one group x 4 adjacent
// output columns, so every input value loaded feeds 4 FMAs and every weight 4.

override WG_X: u32 = 16u;
override WG_Y: u32 = 4u;
override WG: u32 = 64u;

struct ConvParams {
    n: u32,
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    groups: u32,
    kh: u32,
    kw: u32,
    stride_h: u32,
    stride_w: u32,
    pad_top: u32,
    pad_left: u32,
    has_bias: u32,
    // Output-channel tiles (of 4) per group.
    co_tiles: u32,
    // im2col: batch item, first output pixel and pixel count of the chunk.
    batch_index: u32,
    p0: u32,
    pcount: u32,
    // im2col: floats per row of the output (K, or K rounded up with zeros
    // after it, for the matmul's fast kernels).
    col_stride: u32,
}

@group(0) @binding(0) var<uniform> p: ConvParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

fn input_at(base: u32, iy: i32, ix: i32) -> f32 {
    if iy < 0 || ix < 0 || iy >= i32(p.h) || ix >= i32(p.w) {
        return 0.0;
    }
    return x[base + u32(iy) * p.w + u32(ix)];
}

@compute @workgroup_size(WG_X, WG_Y, 1)
fn conv2d(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ox0 = gid.x * 4u;
    let oy = gid.y;
    let tiles = p.groups * p.co_tiles;
    let b = gid.z / tiles;
    let tile = gid.z % tiles;
    let g = tile / p.co_tiles;
    let cin_g = p.cin / p.groups;
    let cout_g = p.cout / p.groups;
    let co_in_g = (tile % p.co_tiles) * 4u;
    if ox0 >= p.ow || oy >= p.oh || b >= p.n {
        return;
    }
    let co0 = g * cout_g + co_in_g;
    // Clamped so loads stay in bounds; channels past the group are not stored.
    let last = g * cout_g + cout_g - 1u;
    let w0 = min(co0, last) * cin_g * p.kh * p.kw;
    let w1 = min(co0 + 1u, last) * cin_g * p.kh * p.kw;
    let w2 = min(co0 + 2u, last) * cin_g * p.kh * p.kw;
    let w3 = min(co0 + 3u, last) * cin_g * p.kh * p.kw;
    var acc: array<vec4<f32>, 4>;
    let iy0 = i32(oy * p.stride_h) - i32(p.pad_top);
    let ix0 = i32(ox0 * p.stride_w) - i32(p.pad_left);
    let sw = i32(p.stride_w);
    for (var ci = 0u; ci < cin_g; ci++) {
        let xbase = (b * p.cin + g * cin_g + ci) * p.h * p.w;
        for (var ky = 0u; ky < p.kh; ky++) {
            let iy = iy0 + i32(ky);
            for (var kx = 0u; kx < p.kw; kx++) {
                let ix = ix0 + i32(kx);
                let xv = vec4<f32>(
                    input_at(xbase, iy, ix),
                    input_at(xbase, iy, ix + sw),
                    input_at(xbase, iy, ix + 2 * sw),
                    input_at(xbase, iy, ix + 3 * sw),
                );
                let wo = (ci * p.kh + ky) * p.kw + kx;
                acc[0] += weight[w0 + wo] * xv;
                acc[1] += weight[w1 + wo] * xv;
                acc[2] += weight[w2 + wo] * xv;
                acc[3] += weight[w3 + wo] * xv;
            }
        }
    }
    for (var i = 0u; i < 4u; i++) {
        if co_in_g + i >= cout_g {
            break;
        }
        let co = co0 + i;
        var bv = 0.0;
        if p.has_bias != 0u {
            bv = bias[co];
        }
        let ybase = ((b * p.cout + co) * p.oh + oy) * p.ow;
        for (var j = 0u; j < 4u; j++) {
            if ox0 + j < p.ow {
                y[ybase + ox0 + j] = acc[i][j] + bv;
            }
        }
    }
}

// Transposed im2col of one batch item (groups = 1): col[pc, (ci, ky, kx)]
// for output pixels p0 .. p0 + pcount, zero where the window leaves the
// padded image. Rows are contiguous in K, the layout the NT matmul reads.
// One invocation writes the kh x kw window of one (pixel, channel): on
// llvmpipe the per-invocation cost dominates such copies.
@compute @workgroup_size(WG)
fn im2col(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.pcount * p.cin {
        return;
    }
    let ci = i % p.cin;
    let pix = p.p0 + i / p.cin;
    let taps = p.kh * p.kw;
    let out = (i / p.cin) * p.col_stride + ci * taps;
    let oy = pix / p.ow;
    let ox = pix % p.ow;
    let base = (p.batch_index * p.cin + ci) * p.h * p.w;
    for (var ky = 0u; ky < p.kh; ky++) {
        let iy = i32(oy * p.stride_h + ky) - i32(p.pad_top);
        for (var kx = 0u; kx < p.kw; kx++) {
            let ix = i32(ox * p.stride_w + kx) - i32(p.pad_left);
            y[out + ky * p.kw + kx] = input_at(base, iy, ix);
        }
    }
}

// Gather form: each output pixel sums the input pixels whose kernel
// footprint covers it; with kernel = stride exactly one tap per axis hits.
@compute @workgroup_size(WG)
fn conv_transpose2d(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n * p.cout * p.oh * p.ow {
        return;
    }
    let ox = i % p.ow;
    let oy = (i / p.ow) % p.oh;
    let co = (i / (p.ow * p.oh)) % p.cout;
    let b = i / (p.ow * p.oh * p.cout);
    var acc = 0.0;
    if p.has_bias != 0u {
        acc = bias[co];
    }
    for (var ky = 0u; ky < p.kh; ky++) {
        let ty = i32(oy + p.pad_top) - i32(ky);
        if ty < 0 || ty % i32(p.stride_h) != 0 {
            continue;
        }
        let iy = u32(ty) / p.stride_h;
        if iy >= p.h {
            continue;
        }
        for (var kx = 0u; kx < p.kw; kx++) {
            let tx = i32(ox + p.pad_left) - i32(kx);
            if tx < 0 || tx % i32(p.stride_w) != 0 {
                continue;
            }
            let ix = u32(tx) / p.stride_w;
            if ix >= p.w {
                continue;
            }
            for (var ci = 0u; ci < p.cin; ci++) {
                let xv = x[((b * p.cin + ci) * p.h + iy) * p.w + ix];
                acc += xv * weight[((ci * p.cout + co) * p.kh + ky) * p.kw + kx];
            }
        }
    }
    y[i] = acc;
}

// Depthwise conv1d over time: x [n, c, t] (h = 1, w = t); pad_left is the
// left padding, the output has ow steps.
@compute @workgroup_size(WG)
fn conv1d_depthwise(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.n * p.cout * p.ow {
        return;
    }
    let t = i % p.ow;
    let ch = (i / p.ow) % p.cout;
    let b = i / (p.ow * p.cout);
    var acc = 0.0;
    if p.has_bias != 0u {
        acc = bias[ch];
    }
    let base = (b * p.cin + ch) * p.w;
    for (var k = 0u; k < p.kw; k++) {
        let ti = i32(t + k) - i32(p.pad_left);
        if ti >= 0 && ti < i32(p.w) {
            acc += x[base + u32(ti)] * weight[ch * p.kw + k];
        }
    }
    y[i] = acc;
}
