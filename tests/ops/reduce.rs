//! Softmax, mean, L2 normalisation, layer and instance norm.

use splatting_tapir::ops::{HostTensor, InstanceNorm, L2Normalize, LayerNorm, Mean, Softmax};

use crate::common::{assert_close, ctx, random, TOL};

fn gpu(t: &splatting_tapir::Tensor) -> HostTensor {
    HostTensor::from_gpu(ctx(), t).unwrap()
}

#[test]
fn softmax_mean_l2_over_every_axis() {
    let c = ctx();
    let mut x = random(&[3, 17, 5], 3);
    for v in &mut x.data {
        *v *= 20.0; // large logits exercise the max subtraction
    }
    let gx = x.to_gpu(c).unwrap();
    for axis in 0..3 {
        let s = Softmax { axis };
        assert_close(
            &gpu(&s.forward(c, &gx).unwrap()),
            &s.reference(&x),
            TOL,
            &format!("softmax {axis}"),
        );
        let m = Mean { axis };
        assert_close(
            &gpu(&m.forward(c, &gx).unwrap()),
            &m.reference(&x),
            TOL,
            &format!("mean {axis}"),
        );
        let l = L2Normalize { axis, eps: 1e-12 };
        assert_close(
            &gpu(&l.forward(c, &gx).unwrap()),
            &l.reference(&x),
            TOL,
            &format!("l2 {axis}"),
        );
    }
    // eps bounds the norm of an all-zero line.
    let z = HostTensor::new(&[2, 3], vec![0.0; 6]);
    let l = L2Normalize {
        axis: 1,
        eps: 1e-12,
    };
    assert_eq!(
        gpu(&l.forward(c, &z.to_gpu(c).unwrap()).unwrap()).data,
        vec![0.0; 6]
    );
}

#[test]
fn layer_norm_with_and_without_bias() {
    let c = ctx();
    let mut x = random(&[7, 9, 45], 4);
    for v in &mut x.data {
        *v = *v * 3.0 + 10.0; // offset mean: a one-pass variance would cancel badly
    }
    let g = random(&[45], 5);
    let b = random(&[45], 6);
    let (gx, gg, gb) = (
        x.to_gpu(c).unwrap(),
        g.to_gpu(c).unwrap(),
        b.to_gpu(c).unwrap(),
    );
    for eps in [1e-5, 1e-6] {
        let ln = LayerNorm { eps };
        let got = gpu(&ln.forward(c, &gx, &gg, Some(&gb)).unwrap());
        assert_close(
            &got,
            &ln.reference(&x, &g, Some(&b)),
            TOL,
            "layer norm + bias",
        );
        let got = gpu(&ln.forward(c, &gx, &gg, None).unwrap());
        assert_close(
            &got,
            &ln.reference(&x, &g, None),
            TOL,
            "layer norm, no bias",
        );
    }
    assert!(LayerNorm { eps: 1e-5 }
        .forward(c, &gx, &random(&[44], 1).to_gpu(c).unwrap(), None)
        .is_err());
}

#[test]
fn instance_norm_affine() {
    let c = ctx();
    let x = random(&[2, 5, 9, 11], 7);
    let g = random(&[5], 8);
    let b = random(&[5], 9);
    let (gx, gg, gb) = (
        x.to_gpu(c).unwrap(),
        g.to_gpu(c).unwrap(),
        b.to_gpu(c).unwrap(),
    );
    let op = InstanceNorm { eps: 1e-5 };
    let got = gpu(&op.forward(c, &gx, Some((&gg, &gb))).unwrap());
    assert_close(
        &got,
        &op.reference(&x, Some((&g, &b))),
        TOL,
        "instance norm affine",
    );
    let got = gpu(&op.forward(c, &gx, None).unwrap());
    assert_close(&got, &op.reference(&x, None), TOL, "instance norm");
}

#[test]
fn long_lines_and_many_lines() {
    // Axes far longer than one invocation may loop on llvmpipe (65,535
    // iterations), and more lines than workgroups per dimension.
    let c = ctx();
    let x = random(&[2, 150_000], 15);
    let gx = x.to_gpu(c).unwrap();
    let m = Mean { axis: 1 };
    assert_close(
        &gpu(&m.forward(c, &gx).unwrap()),
        &m.reference(&x),
        TOL,
        "mean over 150k",
    );
    let s = Softmax { axis: 1 };
    assert_close(
        &gpu(&s.forward(c, &gx).unwrap()),
        &s.reference(&x),
        TOL,
        "softmax over 150k",
    );
    // Too long for one subgroup's loop budget on CPU adapters: the
    // workgroup-per-line kernel takes over.
    let x3 = random(&[1, 300_001], 19);
    assert_close(
        &gpu(&s.forward(c, &x3.to_gpu(c).unwrap()).unwrap()),
        &s.reference(&x3),
        TOL,
        "softmax over 300k",
    );
    let g = random(&[150_000], 16);
    let ln = LayerNorm { eps: 1e-5 };
    let got = gpu(&ln.forward(c, &gx, &g.to_gpu(c).unwrap(), None).unwrap());
    assert_close(
        &got,
        &ln.reference(&x, &g, None),
        TOL,
        "layer norm over 150k",
    );
    let many = random(&[70_000, 3], 17);
    let l = L2Normalize {
        axis: 1,
        eps: 1e-12,
    };
    let got = gpu(&l.forward(c, &many.to_gpu(c).unwrap()).unwrap());
    assert_close(&got, &l.reference(&many), TOL, "70k lines");
}

#[test]
fn softmax_into_a_zero_padded_axis() {
    let c = ctx();
    let x = random(&[3, 4, 7], 18);
    let s = Softmax { axis: 1 };
    let got = gpu(&s.forward_padded(c, &x.to_gpu(c).unwrap(), 6).unwrap());
    let want = s.reference(&x);
    assert_eq!(got.shape, vec![3, 6, 7]);
    for o in 0..3 {
        for a in 0..6 {
            for j in 0..7 {
                let g = got.data[(o * 6 + a) * 7 + j];
                let w = if a < 4 {
                    want.data[(o * 4 + a) * 7 + j]
                } else {
                    0.0
                };
                assert!((g - w).abs() < 1e-6, "({o},{a},{j}): {g} vs {w}");
            }
        }
    }
}
