//! Poison values (issue 17, as brush's suite): every op fed NaN, infinity,
//! huge values and empty shapes gives a clear error or an output, never a
//! panic, a hang or a lost device (a control op runs correctly after each);
//! a poisoned element does not leak into rows that do not read it; and the
//! ops that normalise (softmax, L2 normalisation, mean) stay finite on huge
//! finite inputs.

use splatting_tapir::ops::{
    Activation, Attention, AvgPool2, Binary, BinaryOp, Concat, Conv2d, ExclusiveScan, L2Normalize,
    LayerNorm, Matmul, Mean, Permute, RadixSort, Resize, Softmax, Unary,
};
use splatting_tapir::{GpuContext, GpuError, Tensor};

use crate::common::ctx;

type Op = Box<dyn Fn(&GpuContext, &Tensor) -> Result<Tensor, GpuError>>;

/// Ops over a `[R, C]` input (rank-4 ops see it as `[1, 1, R, C]`).
fn ops() -> Vec<(&'static str, bool, Op)> {
    let as4 = |x: &Tensor| {
        let s = x.shape().to_vec();
        x.reshape(&[1, 1, s[0], s[1]])
    };
    vec![
        // (name, row-local: row i of the output reads only row i of the input, op)
        (
            "unary gelu",
            true,
            Box::new(|c, x| {
                Unary {
                    act: Activation::GeluErf,
                    scale: 1.0,
                    shift: 0.0,
                }
                .forward(c, x)
            }),
        ),
        (
            "binary mul",
            true,
            Box::new(|c, x| {
                Binary {
                    op: BinaryOp::Mul,
                    act: Activation::None,
                }
                .forward(c, x, x)
            }),
        ),
        (
            "softmax",
            true,
            Box::new(|c, x| Softmax { axis: 1 }.forward(c, x)),
        ),
        (
            "mean",
            true,
            Box::new(|c, x| Mean { axis: 1 }.forward(c, x)),
        ),
        (
            "l2 normalize",
            true,
            Box::new(|c, x| {
                L2Normalize {
                    axis: 1,
                    eps: 1e-12,
                }
                .forward(c, x)
            }),
        ),
        (
            "layer norm",
            true,
            Box::new(|c, x| {
                let g = Tensor::full(c, &[x.shape()[1]], 1.0)?;
                LayerNorm { eps: 1e-5 }.forward(c, x, &g, None)
            }),
        ),
        (
            "matmul x W",
            true,
            Box::new(|c, x| {
                let k = x.shape()[1];
                let w = Tensor::full(c, &[k, 3], 0.5)?;
                Matmul::default().forward(c, x, &w, None)
            }),
        ),
        (
            "permute",
            false,
            Box::new(|c, x| Permute { perm: vec![1, 0] }.forward(c, x)),
        ),
        (
            "concat",
            false,
            Box::new(|c, x| Concat { axis: 0 }.forward(c, &[x, x])),
        ),
        (
            "attention",
            false,
            Box::new(|c, x| {
                let s = x.shape().to_vec();
                let q = x.reshape(&[1, s[0], s[1]])?;
                Attention {
                    kernel: None,
                    heads: 1,
                    scale: None,
                }
                .forward(c, &q, &q, &q)
            }),
        ),
        (
            "conv2d 3x3",
            false,
            Box::new(move |c, x| {
                let w = Tensor::full(c, &[2, 1, 3, 3], 0.1)?;
                Conv2d::new(1, 1).forward(c, &as4(x)?, &w, None)
            }),
        ),
        (
            "resize bilinear",
            false,
            Box::new(move |c, x| {
                let s = x.shape().to_vec();
                Resize::bilinear((2 * s[0], 2 * s[1]), false).forward(c, &as4(x)?)
            }),
        ),
        (
            "resize antialiased",
            false,
            Box::new(move |c, x| {
                let s = x.shape().to_vec();
                Resize::antialiased((s[0].div_ceil(2), s[1].div_ceil(3))).forward(c, &as4(x)?)
            }),
        ),
        (
            "avg pool 2",
            false,
            Box::new(move |c, x| AvgPool2.forward(c, &as4(x)?)),
        ),
    ]
}

/// The device still works: a matmul with a known answer.
fn control(c: &GpuContext, what: &str) {
    c.sync()
        .unwrap_or_else(|e| panic!("{what}: device error afterwards: {e}"));
    let a = Tensor::from_slice(c, &[1.0, 2.0, 3.0, 4.0], &[2, 2]).unwrap();
    let p = Matmul::default().forward(c, &a, &a, None).unwrap();
    assert_eq!(
        p.to_vec(c).unwrap(),
        vec![7.0, 10.0, 15.0, 22.0],
        "{what}: control op wrong afterwards"
    );
}

#[test]
fn ops_survive_nan_infinity_huge_values_and_empty_shapes() {
    let c = ctx();
    let (rows, cols) = (4, 8);
    let base: Vec<f32> = (0..rows * cols)
        .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3)
        .collect();
    let poisons: Vec<(&str, Vec<f32>)> = vec![
        ("NaN", {
            let mut v = base.clone();
            v[3] = f32::NAN;
            v
        }),
        ("+inf", {
            let mut v = base.clone();
            v[3] = f32::INFINITY;
            v
        }),
        ("-inf", {
            let mut v = base.clone();
            v[5] = f32::NEG_INFINITY;
            v
        }),
        ("huge", base.iter().map(|v| v.signum() * 1e30).collect()),
    ];
    for (name, local, op) in ops() {
        for (poison, data) in &poisons {
            let what = format!("{name} on {poison}");
            let x = Tensor::from_slice(c, data, &[rows, cols]).unwrap();
            let y = op(c, &x).unwrap_or_else(|e| panic!("{what}: {e}"));
            let out = y.to_vec(c).unwrap();
            control(c, &what);
            if local && *poison != "huge" {
                // Rows 1.. never read the poisoned element of row 0.
                let per = out.len() / rows;
                assert!(
                    out[per..].iter().all(|v| v.is_finite()),
                    "{what}: the poison leaked into other rows"
                );
            }
            if *poison == "huge" && matches!(name, "softmax" | "l2 normalize" | "mean") {
                assert!(out.iter().all(|v| v.is_finite()), "{what}: not finite");
            }
        }
        // An empty input: a clear shape error or an empty output.
        let what = format!("{name} on an empty [0, {cols}]");
        let empty = Tensor::from_slice(c, &[], &[0, cols]);
        match empty.and_then(|e| op(c, &e)) {
            Ok(y) => assert_eq!(y.numel(), 0, "{what}"),
            Err(e) => assert!(!e.to_string().is_empty(), "{what}: an error without words"),
        }
        control(c, &what);
    }
}

#[test]
fn scan_and_sort_survive_extreme_keys_and_empty_input() {
    let c = ctx();
    // All-ones keys (a culled splat's u32::MAX, or NaN's bits) sort stably.
    let n = 1000;
    let keys = Tensor::from_u32(c, &vec![u32::MAX; n], &[n]).unwrap();
    let ids: Vec<u32> = (0..n as u32).collect();
    let values = Tensor::from_u32(c, &ids, &[n]).unwrap();
    let (k, v) = RadixSort { bits: 32 }
        .forward(c, &keys, &values, n)
        .unwrap();
    assert!(k.to_u32_vec(c).unwrap().iter().all(|&x| x == u32::MAX));
    assert_eq!(v.to_u32_vec(c).unwrap(), ids, "equal keys keep their order");
    // Nothing to sort or scan.
    let one = Tensor::from_u32(c, &[5], &[1]).unwrap();
    let sorted = RadixSort { bits: 32 }.forward(c, &one, &one, 0);
    match sorted {
        Ok((k, _)) => assert!(k.numel() <= 1),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
    let _ = ExclusiveScan.forward(c, &one, 0);
    control(c, "sort and scan of nothing");
    // A scan whose total overflows u32 wraps, as WGSL's u32 adds do, and
    // the device carries on.
    let big = Tensor::from_u32(c, &[u32::MAX / 2; 5], &[5]).unwrap();
    ExclusiveScan.forward(c, &big, 5).unwrap();
    control(c, "an overflowing scan");
}
