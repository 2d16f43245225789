// What every matmul kernel shares: the parameter block (mirrored by
// ops::matmul::MatmulParams, checked by a test), the bias and output
// bindings, and the epilogue C = act(alpha * acc + bias).
//#include "common/activation.wgsl"

struct MatmulParams {
    m: u32,
    n: u32,
    k: u32,
    batch: u32,
    a_batch_stride: u32,
    b_batch_stride: u32,
    trans_b: u32,
    act: u32,
    has_bias: u32,
    alpha: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: MatmulParams;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

// Stores columns n0..n0+3 of one row of C (those inside the matrix).
fn store_row(batch: u32, row: u32, n0: u32, acc: vec4<f32>) {
    if row >= p.m {
        return;
    }
    let base = batch * p.m * p.n + row * p.n;
    for (var j = 0u; j < 4u; j++) {
        let col = n0 + j;
        if col < p.n {
            var v = p.alpha * acc[j];
            // has_bias: 0 none, 1 per column ([N]), 2 per row ([M]).
            if p.has_bias == 1u {
                v += bias[col];
            } else if p.has_bias == 2u {
                v += bias[row];
            }
            c[base + col] = activate(v, p.act);
        }
    }
}
