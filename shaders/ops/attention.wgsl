// Multi-head scaled dot-product attention, softmax(scale Q K^T) V, computed
// flash-style: each invocation owns one query row of one head and walks the
// keys in tiles of TK with an online softmax, so at most TK scores per query
// exist at any time and memory does not grow with the sequence length.
//
// Q, K, V and the output are addressed by (row stride, column offset, batch
// stride) so they can be read straight out of a fused QKV projection
// [B, N, 3 H D] and written as [B, N, H D] ready for the output projection.
//#include "common/grid.wgsl"

const MAX_D: u32 = 128u;
const TK: u32 = 16u;
override WG: u32 = 64u;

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
}

@group(0) @binding(0) var<uniform> p: AttentionParams;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> o: array<f32>;

@compute @workgroup_size(WG)
fn attention(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(gid, nwg, WG);
    if i >= p.batch * p.heads * p.nq {
        return;
    }
    let qi = i % p.nq;
    let h = (i / p.nq) % p.heads;
    let b = i / (p.nq * p.heads);
    let d = p.d;
    var qv: array<f32, MAX_D>;
    var acc: array<f32, MAX_D>;
    let qbase = b * p.q_batch + qi * p.q_row + p.q_off + h * d;
    for (var c = 0u; c < d; c++) {
        qv[c] = q[qbase + c] * p.scale;
        acc[c] = 0.0;
    }
    let kbase = b * p.k_batch + p.k_off + h * d;
    let vbase = b * p.v_batch + p.v_off + h * d;
    var m = -3.402823e38;
    var l = 0.0;
    for (var j0 = 0u; j0 < p.nk; j0 += TK) {
        let count = min(TK, p.nk - j0);
        var s: array<f32, TK>;
        var tile_max = -3.402823e38;
        for (var t = 0u; t < count; t++) {
            let kr = kbase + (j0 + t) * p.k_row;
            var dot = 0.0;
            for (var c = 0u; c < d; c++) {
                dot += qv[c] * k[kr + c];
            }
            s[t] = dot;
            tile_max = max(tile_max, dot);
        }
        // Rescale what was accumulated under the old maximum.
        let m_new = max(m, tile_max);
        let corr = exp(m - m_new);
        l *= corr;
        for (var c = 0u; c < d; c++) {
            acc[c] *= corr;
        }
        for (var t = 0u; t < count; t++) {
            let pt = exp(s[t] - m_new);
            l += pt;
            let vr = vbase + (j0 + t) * p.v_row;
            for (var c = 0u; c < d; c++) {
                acc[c] += pt * v[vr + c];
            }
        }
        m = m_new;
    }
    let inv = 1.0 / l;
    let obase = b * p.o_batch + qi * (p.heads * d) + h * d;
    for (var c = 0u; c < d; c++) {
        o[obase + c] = acc[c] * inv;
    }
}
