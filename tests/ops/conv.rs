//! Conv2d (stride, asymmetric padding, groups, depthwise), conv-transpose2d
//! and depthwise conv1d with 'same' and causal padding.

use splatting_tapir::ops::{Conv1dDepthwise, Conv2d, ConvTranspose2d, HostTensor, Padding1d};

use crate::common::{assert_close, ctx, random, TOL};

fn gpu(t: &splatting_tapir::Tensor) -> HostTensor {
    HostTensor::from_gpu(ctx(), t).unwrap()
}

fn check_conv2d(op: Conv2d, x: &[usize], w: &[usize], seed: u64) {
    let c = ctx();
    let (xh, wh, bh) = (
        random(x, seed),
        random(w, seed + 1),
        random(&[w[0]], seed + 2),
    );
    let (gx, gw, gb) = (
        xh.to_gpu(c).unwrap(),
        wh.to_gpu(c).unwrap(),
        bh.to_gpu(c).unwrap(),
    );
    let got = gpu(&op.forward(c, &gx, &gw, Some(&gb)).unwrap());
    assert_close(
        &got,
        &op.reference(&xh, &wh, Some(&bh)),
        TOL,
        &format!("{op:?} x{x:?} w{w:?}"),
    );
    let got = gpu(&op.forward(c, &gx, &gw, None).unwrap());
    assert_close(
        &got,
        &op.reference(&xh, &wh, None),
        TOL,
        &format!("{op:?} no bias"),
    );
    // The direct kernel too (forward takes im2col + matmul when ungrouped).
    let got = gpu(&op.forward_direct(c, &gx, &gw, Some(&gb)).unwrap());
    assert_close(
        &got,
        &op.reference(&xh, &wh, Some(&bh)),
        TOL,
        &format!("{op:?} direct"),
    );
}

#[test]
fn conv2d_stride_padding_groups() {
    check_conv2d(Conv2d::new(1, 1), &[2, 3, 11, 13], &[6, 3, 3, 3], 20);
    check_conv2d(Conv2d::new(2, 3), &[1, 4, 17, 15], &[5, 4, 7, 7], 21);
    check_conv2d(
        Conv2d {
            stride: (2, 1),
            padding: (0, 1, 2, 0),
            groups: 1,
        },
        &[1, 2, 9, 10],
        &[3, 2, 3, 2],
        22,
    );
    // Grouped, with output channels per group not a multiple of the 4-channel tile.
    check_conv2d(
        Conv2d {
            groups: 3,
            ..Conv2d::new(1, 1)
        },
        &[1, 6, 8, 9],
        &[9, 2, 3, 3],
        23,
    );
    // Depthwise.
    check_conv2d(
        Conv2d {
            groups: 5,
            ..Conv2d::new(1, 1)
        },
        &[2, 5, 7, 6],
        &[5, 1, 3, 3],
        24,
    );
    // 1x1 and a patch-embedding-like 14x14 stride-14 conv.
    check_conv2d(Conv2d::new(1, 0), &[1, 7, 5, 5], &[9, 7, 1, 1], 25);
    check_conv2d(Conv2d::new(14, 0), &[1, 3, 42, 56], &[8, 3, 14, 14], 26);
    // K = Cin·9 a multiple of 4: the vec4/subgroup matmul runs under im2col.
    check_conv2d(Conv2d::new(1, 1), &[2, 8, 13, 11], &[12, 8, 3, 3], 27);
}

#[test]
fn conv2d_im2col_in_chunks_equals_one_pass() {
    let c = ctx();
    let op = Conv2d::new(1, 1);
    let (x, w, b) = (
        random(&[2, 4, 9, 10], 60),
        random(&[8, 4, 3, 3], 61),
        random(&[8], 62),
    );
    let (gx, gw, gb) = (
        x.to_gpu(c).unwrap(),
        w.to_gpu(c).unwrap(),
        b.to_gpu(c).unwrap(),
    );
    let want = op.reference(&x, &w, Some(&b));
    for chunk in [7, 32, 90, 1000] {
        let got = gpu(&op
            .forward_im2col(c, &gx, &gw, Some(&gb), Some(chunk))
            .unwrap());
        assert_close(&got, &want, TOL, &format!("chunk {chunk}"));
    }
}

/// TAPIR's stem: a 7x7 convolution of RGB, K = 147, which the CPU
/// adapter's fast matmul cannot take (K not in whole 64-float rows): the
/// columns and the weight are padded with zeros to K = 192 for it, one
/// image in one pass (the product is the output) or in chunks.
#[test]
fn conv2d_with_k_padded_for_the_fast_matmul_equals_the_reference() {
    let c = ctx();
    let op = Conv2d::new(2, 3);
    let mm = splatting_tapir::ops::Matmul {
        bias_per_row: true,
        ..splatting_tapir::ops::Matmul::linear()
    };
    let (plain, padded) = (
        mm.kernel_for(c, &[16, 147], &[90, 147]).unwrap(),
        mm.kernel_for(c, &[16, 192], &[90, 192]).unwrap(),
    );
    eprintln!("K = 147: {plain:?}; K = 192: {padded:?}");
    if c.kernel_class() == splatting_tapir::gpu::AdapterClass::Cpu {
        assert_ne!(plain, padded, "the padding is what this test is about");
    }
    for (n, chunk) in [(1, None), (2, None), (1, Some(37))] {
        let (x, w, b) = (
            random(&[n, 3, 20, 18], 70),
            random(&[16, 3, 7, 7], 71),
            random(&[16], 72),
        );
        let want = op.reference(&x, &w, Some(&b));
        let got = gpu(&op
            .forward_im2col(
                c,
                &x.to_gpu(c).unwrap(),
                &w.to_gpu(c).unwrap(),
                Some(&b.to_gpu(c).unwrap()),
                chunk,
            )
            .unwrap());
        assert_close(&got, &want, TOL, &format!("batch {n}, chunk {chunk:?}"));
    }
}

#[test]
fn conv_transpose2d_kernel_equals_stride_and_general() {
    let c = ctx();
    for (op, x, w) in [
        (ConvTranspose2d::new(4), [1, 6, 5, 7], [6, 3, 4, 4]),
        (ConvTranspose2d::new(2), [2, 3, 4, 3], [3, 5, 2, 2]),
        (
            ConvTranspose2d {
                stride: (2, 2),
                padding: (1, 1),
            },
            [1, 2, 5, 6],
            [2, 3, 3, 3],
        ),
    ] {
        let (xh, wh, bh) = (random(&x, 30), random(&w, 31), random(&[w[1]], 32));
        let got = gpu(&op
            .forward(
                c,
                &xh.to_gpu(c).unwrap(),
                &wh.to_gpu(c).unwrap(),
                Some(&bh.to_gpu(c).unwrap()),
            )
            .unwrap());
        assert_close(
            &got,
            &op.reference(&xh, &wh, Some(&bh)),
            TOL,
            &format!("{op:?}"),
        );
    }
}

#[test]
fn depthwise_conv1d_same_and_causal() {
    let c = ctx();
    for k in [3, 4, 1] {
        let (xh, wh, bh) = (
            random(&[2, 5, 23], 40),
            random(&[5, 1, k], 41),
            random(&[5], 42),
        );
        for padding in [Padding1d::Same, Padding1d::Causal] {
            let op = Conv1dDepthwise { padding };
            let got = gpu(&op
                .forward(
                    c,
                    &xh.to_gpu(c).unwrap(),
                    &wh.to_gpu(c).unwrap(),
                    Some(&bh.to_gpu(c).unwrap()),
                )
                .unwrap());
            assert_close(
                &got,
                &op.reference(&xh, &wh, Some(&bh)),
                TOL,
                &format!("{op:?} k={k}"),
            );
        }
    }
    // Causal: output t must not depend on inputs after t.
    let op = Conv1dDepthwise {
        padding: Padding1d::Causal,
    };
    let x = random(&[1, 1, 10], 43);
    let w = random(&[1, 1, 3], 44);
    let mut x2 = x.clone();
    x2.data[7] += 5.0;
    let (a, b) = (op.reference(&x, &w, None), op.reference(&x2, &w, None));
    assert_eq!(a.data[..7], b.data[..7]);
}
