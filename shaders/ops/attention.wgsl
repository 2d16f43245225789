// Multi-head scaled dot-product attention, softmax(scale Q K^T) V, computed
// flash-style and split over keys ("flash decoding"): `attention_partial`
// gives each invocation one query row of one head and one chunk of at most
// KEYS_PER_CHUNK keys, walked in tiles of TK with an online softmax; it
// leaves (max, sum, unnormalised output) per chunk, and `attention_combine`
// merges the chunks. No score matrix is ever stored, and no invocation runs
// more than a bounded number of loop iterations (llvmpipe stops any
// invocation after 65,535 loop iterations in total, silently).
//
// Q, K, V and the output are addressed by (row stride, column offset, batch
// stride) so they can be read straight out of a fused QKV projection
// [B, N, 3 H D] and written as [B, N, H D] ready for the output projection.
// Offsets and strides are in floats; the head dim is a multiple of 4.
//#include "common/grid.wgsl"

const MAX_D4: u32 = 32u;
const TK: u32 = 16u;
override WG: u32 = 64u;
// Head dim / 4, a pipeline constant so the per-dim loops have a fixed trip
// count: the compiler unrolls them and keeps q and acc in registers (3.7x
// faster on llvmpipe than a uniform bound).
override D4: u32 = 16u;

struct AttentionParams {
    batch: u32,
    heads: u32,
    nq: u32,
    nk: u32,
    d: u32,
    scale: f32,
    q_row: u32,
    q_off: u32,
    q_batch: u32,
    k_row: u32,
    k_off: u32,
    k_batch: u32,
    v_row: u32,
    v_off: u32,
    v_batch: u32,
    o_batch: u32,
    chunks: u32,
    keys_per_chunk: u32,
    // Output offset (floats) of this block of queries.
    o_off: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: AttentionParams;
@group(0) @binding(1) var<storage, read> q: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> k: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> v: array<vec4<f32>>;
// Per (row, chunk): d4 vec4s of unnormalised output, then (max, sum, 0, 0).
@group(0) @binding(4) var<storage, read_write> partial: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> partial_in: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> o: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn attention_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.batch * p.heads * p.nq * p.chunks {
        return;
    }
    let chunk = i % p.chunks;
    let row = i / p.chunks;
    let qi = row % p.nq;
    let h = (row / p.nq) % p.heads;
    let b = row / (p.nq * p.heads);
    let d4 = D4;
    var qv: array<vec4<f32>, MAX_D4>;
    var acc: array<vec4<f32>, MAX_D4>;
    let qbase = (b * p.q_batch + qi * p.q_row + p.q_off) / 4u + h * d4;
    for (var c = 0u; c < d4; c++) {
        qv[c] = q[qbase + c] * p.scale;
        acc[c] = vec4<f32>();
    }
    let kbase = (b * p.k_batch + p.k_off) / 4u + h * d4;
    let vbase = (b * p.v_batch + p.v_off) / 4u + h * d4;
    let k_row = p.k_row / 4u;
    let v_row = p.v_row / 4u;
    let first = chunk * p.keys_per_chunk;
    let last = min(first + p.keys_per_chunk, p.nk);
    var m = -3.402823e38;
    var l = 0.0;
    for (var j0 = first; j0 < last; j0 += TK) {
        let count = min(TK, last - j0);
        var s: array<f32, TK>;
        var tile_max = -3.402823e38;
        for (var t = 0u; t < count; t++) {
            let kr = kbase + (j0 + t) * k_row;
            var dot4 = vec4<f32>();
            for (var c = 0u; c < d4; c++) {
                dot4 += qv[c] * k[kr + c];
            }
            let sc = dot4.x + dot4.y + dot4.z + dot4.w;
            s[t] = sc;
            tile_max = max(tile_max, sc);
        }
        // Rescale what was accumulated under the old maximum.
        let m_new = max(m, tile_max);
        let corr = exp(m - m_new);
        l *= corr;
        for (var c = 0u; c < d4; c++) {
            acc[c] *= corr;
        }
        for (var t = 0u; t < count; t++) {
            let pt = exp(s[t] - m_new);
            l += pt;
            let vr = vbase + (j0 + t) * v_row;
            for (var c = 0u; c < d4; c++) {
                acc[c] += pt * v[vr + c];
            }
        }
        m = m_new;
    }
    let out = i * (d4 + 1u);
    for (var c = 0u; c < d4; c++) {
        partial[out + c] = acc[c];
    }
    partial[out + d4] = vec4<f32>(m, l, 0.0, 0.0);
}

@compute @workgroup_size(WG)
fn attention_combine(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = linear_id(gid, nwg, WG);
    if row >= p.batch * p.heads * p.nq {
        return;
    }
    let d4 = p.d / 4u;
    let stride = d4 + 1u;
    let base = row * p.chunks * stride;
    var m = -3.402823e38;
    for (var ch = 0u; ch < p.chunks; ch++) {
        m = max(m, partial_in[base + ch * stride + d4].x);
    }
    var l = 0.0;
    for (var ch = 0u; ch < p.chunks; ch++) {
        let ml = partial_in[base + ch * stride + d4];
        l += ml.y * exp(ml.x - m);
    }
    let qi = row % p.nq;
    let h = (row / p.nq) % p.heads;
    let b = row / (p.nq * p.heads);
    let obase = (b * p.o_batch + p.o_off + qi * p.heads * p.d) / 4u + h * d4;
    for (var c = 0u; c < d4; c++) {
        var acc = vec4<f32>();
        for (var ch = 0u; ch < p.chunks; ch++) {
            let w = exp(partial_in[base + ch * stride + d4].x - m);
            acc += w * partial_in[base + ch * stride + c];
        }
        o[obase + c] = acc / l;
    }
}
