//! Attention, both kernels (online-softmax flash kernel and matmul tiles),
//! against the full-softmax reference.

use splatting_tapir::ops::attention::AttentionKernel;
use splatting_tapir::ops::{Attention, HostTensor, Matmul, Softmax};

use crate::common::{assert_close, ctx, random, TOL};

const KERNELS: [AttentionKernel; 2] = [AttentionKernel::Flash, AttentionKernel::MatmulTiles];

fn with(op: Attention, kernel: AttentionKernel) -> Attention {
    Attention {
        kernel: Some(kernel),
        ..op
    }
}

/// Runs Q, K, V through both kernels and checks each against the reference.
fn check(op: Attention, q: &HostTensor, k: &HostTensor, v: &HostTensor, what: &str) {
    let c = ctx();
    let want = op.reference(q, k, v);
    let (gq, gk, gv) = (
        q.to_gpu(c).unwrap(),
        k.to_gpu(c).unwrap(),
        v.to_gpu(c).unwrap(),
    );
    for kernel in KERNELS {
        let got = with(op, kernel).forward(c, &gq, &gk, &gv).unwrap();
        let got = HostTensor::from_gpu(c, &got).unwrap();
        assert_close(&got, &want, TOL, &format!("{what} {kernel:?}"));
    }
}

#[test]
fn attention_matches_full_softmax() {
    // Key counts that are not multiples of the 16-key tile or the 256-key
    // chunk, odd key counts (the P V matmul falls back from vec4), cross attention.
    for (b, nq, nk, heads, d, seed) in [
        (1, 37, 37, 6, 16, 1),
        (2, 5, 70, 2, 64, 2),
        (1, 1, 1, 1, 8, 3),
        (1, 3, 500, 1, 64, 4),
        (1, 9, 600, 3, 12, 5),
    ] {
        let w = heads * d;
        let mut q = random(&[b, nq, w], seed);
        for v in &mut q.data {
            *v *= 4.0; // peaky softmax
        }
        let k = random(&[b, nk, w], seed + 10);
        let v = random(&[b, nk, w], seed + 20);
        check(
            Attention::new(heads),
            &q,
            &k,
            &v,
            &format!("b{b} nq{nq} nk{nk} h{heads} d{d}"),
        );
    }
}

#[test]
fn fused_qkv_equals_separate_operands() {
    let c = ctx();
    let (b, n, heads, d) = (2, 29, 3, 32);
    let w = heads * d;
    let qkv = random(&[b, n, 3 * w], 7);
    let split = |i: usize| {
        let data = qkv
            .data
            .chunks(3 * w)
            .flat_map(|r| r[i * w..(i + 1) * w].to_vec())
            .collect();
        HostTensor::new(&[b, n, w], data)
    };
    let op = Attention {
        scale: Some(0.3),
        ..Attention::new(heads)
    };
    let want = op.reference(&split(0), &split(1), &split(2));
    let gqkv = qkv.to_gpu(c).unwrap();
    for kernel in KERNELS {
        let got =
            HostTensor::from_gpu(c, &with(op, kernel).forward_fused(c, &gqkv).unwrap()).unwrap();
        assert_close(&got, &want, TOL, &format!("fused qkv {kernel:?}"));
    }
}

#[test]
fn attention_equals_matmul_softmax_composition() {
    // An independent route through other ops' references: Q Kᵀ, softmax, P V.
    let (n, d) = (19, 8);
    let q = random(&[1, n, d], 50);
    let k = random(&[1, n, d], 51);
    let v = random(&[1, n, d], 52);
    let scores = Matmul {
        trans_b: true,
        alpha: 1.0 / (d as f32).sqrt(),
        ..Matmul::default()
    }
    .reference(&q, &k, None);
    let p = Softmax { axis: 2 }.reference(&scores);
    let want = Matmul::default().reference(&p, &v, None);
    assert_close(
        &Attention::new(1).reference(&q, &k, &v),
        &want,
        TOL,
        "reference",
    );
    check(Attention::new(1), &q, &k, &v, "composition");
}

#[test]
fn long_sequences() {
    // 5000 keys x 6 heads: a score matrix for a 5000-token self-attention
    // would be 600 MB, over lavapipe's 128 MiB binding limit; the flash kernel
    // walks 20 key chunks, the tile path sizes its query blocks to fit.
    let (nq, nk, heads, d) = (24, 5000, 6, 64);
    let w = heads * d;
    let q = random(&[1, nq, w], 60);
    let k = random(&[1, nk, w], 61);
    let v = random(&[1, nk, w], 62);
    check(Attention::new(heads), &q, &k, &v, "5000 keys");
}

#[test]
fn vit_small_self_attention_at_1370_tokens() {
    // The Depth-Anything-Small shape at 518x518; checked on the first rows.
    let c = ctx();
    let (n, heads, d, rows) = (1370, 6, 64, 40);
    let w = heads * d;
    let qkv = random(&[1, n, 3 * w], 70);
    let part = |i: usize, len: usize| {
        let data = qkv
            .data
            .chunks(3 * w)
            .take(len)
            .flat_map(|r| r[i * w..(i + 1) * w].to_vec())
            .collect();
        HostTensor::new(&[1, len, w], data)
    };
    let op = Attention::new(heads);
    let want = op.reference(&part(0, rows), &part(1, n), &part(2, n));
    let gqkv = qkv.to_gpu(c).unwrap();
    for kernel in KERNELS {
        let got =
            HostTensor::from_gpu(c, &with(op, kernel).forward_fused(c, &gqkv).unwrap()).unwrap();
        let got_rows = HostTensor::new(&[1, rows, w], got.data[..rows * w].to_vec());
        assert_close(&got_rows, &want, TOL, &format!("1370 tokens {kernel:?}"));
    }
}

#[test]
fn score_tiles_split_into_query_blocks() {
    // 64 heads x 70,000 keys: one query's scores take 17.9 MB, so the
    // matmul-tile path handles 8 queries in 3 blocks of at most 3 under its
    // 64 MiB budget; the flash kernel walks 274 key chunks per query.
    let (nq, nk, heads, d) = (8, 70_000, 64, 4);
    let w = heads * d;
    let q = random(&[1, nq, w], 80);
    let k = random(&[1, nk, w], 81);
    let v = random(&[1, nk, w], 82);
    check(Attention::new(heads), &q, &k, &v, "query blocks");
}
