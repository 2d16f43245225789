// TAPIR's iterative refinement (tapir_model.refine_pips and nets.PIPSMLPMixer):
// the mixer input (local correlations around the current estimate), the
// mixer's depthwise temporal block, and the update of the estimate. The
// mixer's linears and layer norms are the generic ops.
//#include "common/grid.wgsl"
//#include "common/activation.wgsl"

override WG: u32 = 256u;

// Per-track state of a chunk: position [n, T, 2] in initial-resolution
// pixels (x, y), logits [n, T, 2] (occlusion, expected distance) and the
// mixer's feature [n, T, 384] (hires 128 then lowres 256).
const FEAT: u32 = 384u;
const HIRES: u32 = 128u;

struct InputParams {
    queries: u32,
    // Frames of this pass and where they start in the chunk's [n, T, ..] state.
    frames: u32,
    frame0: u32,
    total_frames: u32,
    // Mixer input width: 4 + 384 + 49 * levels.
    width: u32,
    levels: u32,
    side: u32,
    _pad: u32,
    // Per pyramid level: grid height, width, channels, and the factor on x
    // before normalisation (1, or w/h to reproduce torch's map_coordinates_2d,
    // which divides both axes by the height).
    dims: array<vec4<u32>, 3>,
    // Per level: initial-resolution pixels to grid cells (x, y), torch x factor.
    scale: array<vec4<f32>, 3>,
}

@group(0) @binding(0) var<uniform> ip: InputParams;
@group(0) @binding(1) var<storage, read> pos: array<f32>;
@group(0) @binding(2) var<storage, read> logit: array<f32>;
@group(0) @binding(3) var<storage, read> feat: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> grid0: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> grid1: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> grid2: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> mixer_in: array<f32>;

fn grid_texel(level: u32, i: u32) -> vec4<f32> {
    switch level {
        case 0u: { return grid0[i]; }
        case 1u: { return grid1[i]; }
        default: { return grid2[i]; }
    }
}

// Bilinear sample (align_corners=False, zeros outside) of frame `t` of a
// level at pixel (px, py), dotted with the track's feature.
fn correlate(level: u32, t: u32, px: f32, py: f32, feat0: u32) -> f32 {
    let d = ip.dims[level];
    let h = d.x;
    let w = d.y;
    let c4 = d.z / 4u;
    let x0 = floor(px);
    let y0 = floor(py);
    var acc = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let xi = i32(x0) + i32(k & 1u);
        let yi = i32(y0) + i32(k >> 1u);
        if xi < 0 || yi < 0 || xi >= i32(w) || yi >= i32(h) {
            continue;
        }
        let wt = (1.0 - abs(px - f32(xi))) * (1.0 - abs(py - f32(yi)));
        let cell = ((t * h + u32(yi)) * w + u32(xi)) * c4;
        var dot4 = vec4<f32>(0.0);
        for (var ch = 0u; ch < c4; ch++) {
            dot4 += grid_texel(level, cell + ch) * feat[feat0 + ch];
        }
        acc += wt * (dot4.x + dot4.y + dot4.z + dot4.w);
    }
    return acc;
}

// mixer_in[n, t] = [0, 0, occ, expd, feat (384), corr (49 per level)].
@compute @workgroup_size(WG)
fn mixer_input(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= ip.queries * ip.frames * ip.width {
        return;
    }
    let col = i % ip.width;
    let tl = (i / ip.width) % ip.frames;
    let q = i / (ip.width * ip.frames);
    let t = ip.frame0 + tl;
    let track = q * ip.total_frames + t;
    var v = 0.0;
    if col >= 2u && col < 4u {
        v = logit[2u * track + col - 2u];
    } else if col >= 4u && col < 4u + FEAT {
        let f = feat[track * FEAT / 4u + (col - 4u) / 4u];
        v = f[(col - 4u) % 4u];
    } else if col >= 4u + FEAT {
        let k = col - 4u - FEAT;
        let pp = ip.side * ip.side;
        let level = k / pp;
        let s = k % pp;
        let half = f32(ip.side / 2u);
        let sc = ip.scale[level];
        // Cell coordinates of the estimate plus the patch offset; cell i
        // spans i .. i + 1, so its centre is pixel i of the grid.
        let cx = pos[2u * track] * sc.x + f32(s % ip.side) - half;
        let cy = pos[2u * track + 1u] * sc.y + f32(s / ip.side) - half;
        let feat0 = track * FEAT / 4u + select(HIRES / 4u, 0u, level == 0u);
        v = correlate(level, tl, cx * sc.z - 0.5, cy - 0.5, feat0);
    }
    mixer_in[track * ip.width + col] = v;
}

struct MixParams {
    rows: u32,
    frames: u32,
    channels: u32,
    // 1: SAME padding; 2: causal (everything on the left).
    left: u32,
}

@group(0) @binding(0) var<uniform> mp: MixParams;
@group(0) @binding(1) var<storage, read> normed: array<f32>;
@group(0) @binding(2) var<storage, read> skip: array<f32>;
@group(0) @binding(3) var<storage, read> w_up: array<f32>;
@group(0) @binding(4) var<storage, read> b_up: array<f32>;
@group(0) @binding(5) var<storage, read> w_up1: array<f32>;
@group(0) @binding(6) var<storage, read> b_up1: array<f32>;
@group(0) @binding(7) var<storage, read_write> mixed: array<f32>;

// PIPsConvBlock's temporal half, fused: channel c feeds 4 depthwise channels
// o = 4c + j (Conv1d groups=C, 4C outputs), each through conv k3, tanh-GELU,
// depthwise conv k3; x[..., 0::4] + .. + x[..., 3::4] sums the 4 back into c.
// The second conv pads its input (the GELU output) with zeros, so
// out-of-range intermediate samples contribute nothing.
@compute @workgroup_size(WG)
fn temporal_mix(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= mp.rows * mp.frames * mp.channels {
        return;
    }
    let c = i % mp.channels;
    let t = i32((i / mp.channels) % mp.frames);
    let seq = i / (mp.channels * mp.frames);
    let frames = i32(mp.frames);
    let left = i32(mp.left);
    // The 5 inputs the two k3 convs can reach: x[t - 2 left + m], m = 0..4.
    var xs: array<f32, 5>;
    for (var m = 0; m < 5; m++) {
        let s = t - 2 * left + m;
        xs[m] = 0.0;
        if s >= 0 && s < frames {
            xs[m] = normed[(seq * mp.frames + u32(s)) * mp.channels + c];
        }
    }
    var out = 0.0;
    for (var j = 0u; j < 4u; j++) {
        let o = 4u * c + j;
        var acc = b_up1[o];
        for (var k2 = 0; k2 < 3; k2++) {
            let s = t + k2 - left;
            if s < 0 || s >= frames {
                continue;
            }
            var h = b_up[o];
            for (var k1 = 0; k1 < 3; k1++) {
                h += w_up[3u * o + u32(k1)] * xs[k1 + k2];
            }
            acc += w_up1[3u * o + u32(k2)] * activate(h, ACT_GELU_TANH);
        }
        out += acc;
    }
    mixed[i] = out + skip[i];
}

struct UpdateParams {
    rows: u32,
    // Mixer output width (4 + 384).
    width: u32,
    // Refinement-resolution pixels to initial-resolution pixels (x, y).
    scale_x: f32,
    scale_y: f32,
}

@group(0) @binding(0) var<uniform> up: UpdateParams;
@group(0) @binding(1) var<storage, read> res: array<f32>;
@group(0) @binding(2) var<storage, read_write> pos_rw: array<f32>;
@group(0) @binding(3) var<storage, read_write> logit_rw: array<f32>;
@group(0) @binding(4) var<storage, read_write> feat_rw: array<f32>;

// pos += res[0:2] · scale; logits += res[2:4]; feat += res[4:].
@compute @workgroup_size(WG)
fn update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= up.rows * up.width {
        return;
    }
    let row = i / up.width;
    let col = i % up.width;
    let r = res[i];
    if col < 2u {
        pos_rw[2u * row + col] += r * select(up.scale_y, up.scale_x, col == 0u);
    } else if col < 4u {
        logit_rw[2u * row + col - 2u] += r;
    } else {
        feat_rw[row * FEAT + col - 4u] += r;
    }
}

struct TileParams {
    queries: u32,
    frames: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> tp: TileParams;
@group(0) @binding(1) var<storage, read> q_hires: array<f32>;
@group(0) @binding(2) var<storage, read> q_lowres: array<f32>;
@group(0) @binding(3) var<storage, read_write> feat_out: array<f32>;

// The first iteration at a resolution starts from the query features on every frame.
@compute @workgroup_size(WG)
fn tile_queries(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= tp.queries * tp.frames * FEAT {
        return;
    }
    let col = i % FEAT;
    let q = i / (FEAT * tp.frames);
    if col < HIRES {
        feat_out[i] = q_hires[q * HIRES + col];
    } else {
        feat_out[i] = q_lowres[q * (FEAT - HIRES) + col - HIRES];
    }
}

struct StepParams {
    rows: u32,
    channels: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> sp: StepParams;
@group(0) @binding(1) var<storage, read> step_normed: array<f32>;
@group(0) @binding(2) var<storage, read> step_skip: array<f32>;
// Per depthwise channel o: mlp1_up weight (3), bias, mlp1_up_1 weight (3), bias.
@group(0) @binding(3) var<storage, read> step_w: array<f32>;
// The causal state: the last two normalised inputs [rows, 2, C] and the last
// two GELU outputs [rows, 2, 4C], oldest first; updated in place.
@group(0) @binding(4) var<storage, read_write> x_ctx: array<f32>;
@group(0) @binding(5) var<storage, read_write> h_ctx: array<f32>;
@group(0) @binding(6) var<storage, read_write> step_out: array<f32>;

// temporal_mix (causal) for one new frame, given the state of the two before
// it: what tapnet's PIPsConvBlock computes with a causal_context. A zero
// state is the zero padding before the first frame, so stepping through a
// video equals the causal convolution over all of it.
@compute @workgroup_size(WG)
fn temporal_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= sp.rows * sp.channels {
        return;
    }
    let c = i % sp.channels;
    let row = i / sp.channels;
    let xb = row * 2u * sp.channels + c;
    let x0 = x_ctx[xb];
    let x1 = x_ctx[xb + sp.channels];
    let x2 = step_normed[i];
    var out = step_skip[i];
    let wide = 4u * sp.channels;
    for (var j = 0u; j < 4u; j++) {
        let o = 4u * c + j;
        let w = o * 8u;
        let h = activate(step_w[w + 3u] + step_w[w] * x0 + step_w[w + 1u] * x1 + step_w[w + 2u] * x2, ACT_GELU_TANH);
        let hb = row * 2u * wide + o;
        let h0 = h_ctx[hb];
        let h1 = h_ctx[hb + wide];
        out += step_w[w + 7u] + step_w[w + 4u] * h0 + step_w[w + 5u] * h1 + step_w[w + 6u] * h;
        h_ctx[hb] = h1;
        h_ctx[hb + wide] = h;
    }
    x_ctx[xb] = x1;
    x_ctx[xb + sp.channels] = x2;
    step_out[i] = out;
}
