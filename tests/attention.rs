//! Flash-style attention against the full-softmax reference.

use splatting_tapir::ops::{Attention, HostTensor, Matmul};

use crate::common::{assert_close, ctx, random, TOL};

#[test]
fn attention_matches_full_softmax() {
    let c = ctx();
    // Key counts that are not multiples of the 16-key tile, cross attention.
    for (b, nq, nk, heads, d, seed) in [
        (1, 37, 37, 6, 16, 1),
        (2, 5, 70, 2, 64, 2),
        (1, 1, 1, 1, 8, 3),
        (1, 3, 500, 1, 64, 4),
    ] {
        let w = heads * d;
        let mut q = random(&[b, nq, w], seed);
        for v in &mut q.data {
            *v *= 4.0; // peaky softmax
        }
        let k = random(&[b, nk, w], seed + 10);
        let v = random(&[b, nk, w], seed + 20);
        let op = Attention { heads, scale: None };
        let got = op
            .forward(
                c,
                &q.to_gpu(c).unwrap(),
                &k.to_gpu(c).unwrap(),
                &v.to_gpu(c).unwrap(),
            )
            .unwrap();
        let got = HostTensor::from_gpu(c, &got).unwrap();
        assert_close(
            &got,
            &op.reference(&q, &k, &v),
            TOL,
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
        let mut t = Vec::new();
        for row in qkv.data.chunks(3 * w) {
            t.extend_from_slice(&row[i * w..(i + 1) * w]);
        }
        HostTensor::new(&[b, n, w], t)
    };
    let op = Attention {
        heads,
        scale: Some(0.3),
    };
    let got =
        HostTensor::from_gpu(c, &op.forward_fused(c, &qkv.to_gpu(c).unwrap()).unwrap()).unwrap();
    assert_close(
        &got,
        &op.reference(&split(0), &split(1), &split(2)),
        TOL,
        "fused qkv",
    );
}

#[test]
fn attention_equals_matmul_softmax_composition() {
    // An independent route through other ops: Q Kᵀ, softmax, P V.
    let c = ctx();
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
    let p = splatting_tapir::ops::Softmax { axis: 2 }.reference(&scores);
    let want = Matmul::default().reference(&p, &v, None);
    let op = Attention {
        heads: 1,
        scale: None,
    };
    let got = op
        .forward(
            c,
            &q.to_gpu(c).unwrap(),
            &k.to_gpu(c).unwrap(),
            &v.to_gpu(c).unwrap(),
        )
        .unwrap();
    assert_close(
        &HostTensor::from_gpu(c, &got).unwrap(),
        &want,
        TOL,
        "composition",
    );
}

#[test]
fn long_sequences_never_store_the_score_matrix() {
    // 5000 keys x 6 heads: a materialised score matrix for a 5000-token
    // self-attention would be 600 MB, over lavapipe's 128 MiB binding limit.
    let c = ctx();
    let (nq, nk, heads, d) = (24, 5000, 6, 64);
    let w = heads * d;
    let q = random(&[1, nq, w], 60);
    let k = random(&[1, nk, w], 61);
    let v = random(&[1, nk, w], 62);
    let op = Attention { heads, scale: None };
    let got = op
        .forward(
            c,
            &q.to_gpu(c).unwrap(),
            &k.to_gpu(c).unwrap(),
            &v.to_gpu(c).unwrap(),
        )
        .unwrap();
    let got = HostTensor::from_gpu(c, &got).unwrap();
    assert_close(&got, &op.reference(&q, &k, &v), TOL, "5000 keys");
}

#[test]
fn vit_small_self_attention_at_1370_tokens() {
    // The Depth-Anything-Small shape at 518x518; checked on the first rows.
    let c = ctx();
    let (n, heads, d, rows) = (1370, 6, 64, 40);
    let w = heads * d;
    let qkv = random(&[1, n, 3 * w], 70);
    let op = Attention { heads, scale: None };
    let got =
        HostTensor::from_gpu(c, &op.forward_fused(c, &qkv.to_gpu(c).unwrap()).unwrap()).unwrap();
    let part = |i: usize, len: usize| {
        let data = qkv
            .data
            .chunks(3 * w)
            .take(len)
            .flat_map(|r| r[i * w..(i + 1) * w].to_vec())
            .collect();
        HostTensor::new(&[1, len, w], data)
    };
    let want = op.reference(&part(0, rows), &part(1, n), &part(2, n));
    let got_rows = HostTensor::new(&[1, rows, w], got.data[..rows * w].to_vec());
    assert_close(&got_rows, &want, TOL, "1370 tokens");
}
