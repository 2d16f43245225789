//! Unary and broadcasting binary ops against their CPU references.

use splatting_tapir::ops::{Activation, Binary, BinaryOp, HostTensor, Unary};

use crate::common::{assert_close, ctx, random, TOL};

#[test]
fn unary_activations_match_reference() {
    let c = ctx();
    // An odd size (scalar kernel) and a multiple of 4 (vec4 kernel), values
    // spanning the activations' interesting ranges.
    for shape in [[3, 1031], [4, 1031]] {
        let mut x = random(&shape, 11);
        for v in &mut x.data {
            *v *= 8.0;
        }
        let gx = x.to_gpu(c).unwrap();
        for act in Activation::ALL {
            let op = Unary {
                act,
                scale: 1.5,
                shift: -0.25,
            };
            let got = HostTensor::from_gpu(c, &op.forward(c, &gx).unwrap()).unwrap();
            assert_close(&got, &op.reference(&x), TOL, &format!("{act:?} {shape:?}"));
        }
    }
}

#[test]
fn binary_broadcasts_like_numpy() {
    let c = ctx();
    let cases: &[(&[usize], &[usize])] = &[
        (&[4, 5, 6], &[4, 5, 6]),
        (&[3, 5, 7], &[3, 5, 7]),
        (&[4, 5, 6], &[6]),
        (&[4, 1, 6], &[1, 5, 1]),
        (&[7], &[3, 1]),
        (&[2, 3, 1, 5], &[3, 4, 1]),
    ];
    for (i, (sa, sb)) in cases.iter().enumerate() {
        let a = random(sa, 100 + i as u64);
        let mut b = random(sb, 200 + i as u64);
        for v in &mut b.data {
            *v += 2.0; // keep division well conditioned
        }
        let (ga, gb) = (a.to_gpu(c).unwrap(), b.to_gpu(c).unwrap());
        for op in [BinaryOp::Add, BinaryOp::Sub, BinaryOp::Mul, BinaryOp::Div] {
            let k = Binary {
                op,
                act: Activation::Relu,
            };
            let got = HostTensor::from_gpu(c, &k.forward(c, &ga, &gb).unwrap()).unwrap();
            assert_close(
                &got,
                &k.reference(&a, &b),
                TOL,
                &format!("{op:?} {sa:?} {sb:?}"),
            );
        }
    }
    let bad = Binary::new(BinaryOp::Add).forward(
        c,
        &random(&[3, 4], 1).to_gpu(c).unwrap(),
        &random(&[5], 2).to_gpu(c).unwrap(),
    );
    assert!(bad.unwrap_err().to_string().contains("do not broadcast"));
}
