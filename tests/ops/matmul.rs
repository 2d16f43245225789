//! Batched matmul: every kernel variant, transposes, bias, activation,
//! broadcasting and sizes that are not multiples of any tile.

use splatting_tapir::ops::matmul::MatmulKernel;
use splatting_tapir::ops::{Activation, HostTensor, Matmul};

use crate::common::{assert_close, ctx, random, TOL};

const KERNELS: [MatmulKernel; 7] = [
    MatmulKernel::Subgroup8Texture,
    MatmulKernel::Register { wg_x: 8, wg_y: 8 },
    MatmulKernel::Register { wg_x: 4, wg_y: 2 },
    MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 },
    MatmulKernel::Subgroup8,
    MatmulKernel::Tiled {
        wg_x: 8,
        wg_y: 8,
        bk: 8,
    },
    // What every GPU adapter gets (`for_class(Gpu)`).
    MatmulKernel::Tiled {
        wg_x: 16,
        wg_y: 16,
        bk: 16,
    },
];

#[test]
fn every_class_default_is_in_the_kernel_list() {
    use splatting_tapir::gpu::AdapterClass;
    for class in [AdapterClass::Cpu, AdapterClass::Gpu] {
        assert!(
            KERNELS.contains(&MatmulKernel::for_class(class)),
            "{class:?}'s default is not tested"
        );
    }
}

#[test]
fn the_kernel_that_runs_is_reported_with_its_fallbacks() {
    let c = ctx();
    let info = c.adapter_info();
    let sg8 = c.features().subgroups && info.subgroup_min_size == 8 && info.subgroup_max_size == 8;
    let with = |k| Matmul {
        kernel: Some(k),
        ..Matmul::default()
    };
    // K a multiple of 64: the texture kernel runs where subgroups are 8 wide.
    let got = with(MatmulKernel::Subgroup8Texture)
        .kernel_for(c, &[32, 64], &[64, 64])
        .unwrap();
    let want = if sg8 {
        MatmulKernel::Subgroup8Texture
    } else {
        MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 }
    };
    assert_eq!(got, want);
    // K not a multiple of 4: the vector kernels fall back to the scalar one.
    for k in [
        MatmulKernel::Subgroup8,
        MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 },
    ] {
        assert_eq!(
            with(k).kernel_for(c, &[5, 7], &[7, 3]).unwrap(),
            MatmulKernel::Register { wg_x: 8, wg_y: 8 }
        );
    }
    // Tiled has no shape rule: it runs as asked.
    let tiled = MatmulKernel::Tiled {
        wg_x: 16,
        wg_y: 16,
        bk: 16,
    };
    assert_eq!(with(tiled).kernel_for(c, &[5, 7], &[7, 3]).unwrap(), tiled);
    // With no kernel asked for, the kernel class's default.
    let default = Matmul::default()
        .kernel_for(c, &[32, 64], &[64, 64])
        .unwrap();
    match c.kernel_class() {
        splatting_tapir::gpu::AdapterClass::Gpu => assert_eq!(default, tiled),
        splatting_tapir::gpu::AdapterClass::Cpu => assert_eq!(default, want),
    }
    eprintln!(
        "kernel class {:?}: the default matmul is {default:?}",
        c.kernel_class()
    );
}

fn check(mm: Matmul, a_shape: &[usize], b_shape: &[usize], bias: bool, seed: u64) {
    let c = ctx();
    let a = random(a_shape, seed);
    let b = random(b_shape, seed + 1);
    let n = if mm.bias_per_row {
        a_shape[a_shape.len() - 2]
    } else if mm.trans_b {
        b_shape[b_shape.len() - 2]
    } else {
        b_shape[b_shape.len() - 1]
    };
    let bias = bias.then(|| random(&[n], seed + 2));
    let want = mm.reference(&a, &b, bias.as_ref());
    let (ga, gb) = (a.to_gpu(c).unwrap(), b.to_gpu(c).unwrap());
    let gbias = bias.as_ref().map(|t| t.to_gpu(c).unwrap());
    for kernel in KERNELS {
        let k = Matmul {
            kernel: Some(kernel),
            ..mm
        };
        let got = k.forward(c, &ga, &gb, gbias.as_ref()).unwrap();
        let got = HostTensor::from_gpu(c, &got).unwrap();
        assert_close(
            &got,
            &want,
            TOL,
            &format!("{k:?} A{a_shape:?} B{b_shape:?}"),
        );
    }
}

#[test]
fn plain_and_odd_sizes() {
    for (i, &(m, k, n)) in [
        (1, 1, 1),
        (4, 4, 4),
        (33, 17, 65),
        (70, 129, 31),
        (5, 300, 3),
    ]
    .iter()
    .enumerate()
    {
        check(Matmul::default(), &[m, k], &[k, n], false, 10 + i as u64);
    }
}

#[test]
fn vec4_shapes_with_ragged_edges() {
    // K and N multiples of 4 (the vec4 and subgroup kernels run), M and N
    // not multiples of their 16- and 32-wide tiles.
    for (i, &(m, k, n)) in [(37, 20, 44), (1, 4, 4), (70, 132, 100), (16, 64, 32)]
        .iter()
        .enumerate()
    {
        check(Matmul::default(), &[m, k], &[k, n], true, 90 + i as u64);
        check(Matmul::linear(), &[m, k], &[n, k], true, 95 + i as u64);
    }
    check(Matmul::linear(), &[2, 3, 9, 12], &[2, 3, 28, 12], false, 99);
    check(Matmul::default(), &[3, 9, 12], &[12, 8], false, 100);
}

#[test]
fn texture_operand_shapes() {
    // K (and N) multiples of 64: the texture kernel runs, with ragged M and
    // N tiles, batches, a broadcast weight and transposed B.
    check(Matmul::default(), &[37, 64], &[64, 128], true, 120);
    check(Matmul::linear(), &[70, 128], &[50, 128], true, 121);
    check(Matmul::default(), &[3, 9, 64], &[3, 64, 64], false, 122);
    check(Matmul::linear(), &[2, 33, 192], &[96, 192], false, 123);
}

#[test]
fn linear_layout_bias_and_activations() {
    for (i, act) in Activation::ALL.into_iter().enumerate() {
        let mm = Matmul {
            act,
            alpha: 0.75,
            ..Matmul::linear()
        };
        check(mm, &[37, 45], &[19, 45], true, 50 + i as u64);
    }
}

#[test]
fn bias_per_row() {
    let mm = Matmul {
        bias_per_row: true,
        ..Matmul::default()
    };
    check(mm, &[37, 64], &[64, 128], true, 130);
    check(mm, &[2, 19, 12], &[2, 12, 33], true, 131);
    let wrong = random(&[128], 5).to_gpu(ctx()).unwrap();
    let (a, b) = (random(&[37, 64], 6), random(&[64, 128], 7));
    let (a, b) = (a.to_gpu(ctx()).unwrap(), b.to_gpu(ctx()).unwrap());
    assert!(
        mm.forward(ctx(), &a, &b, Some(&wrong)).is_err(),
        "per-row bias is [M]"
    );
}

#[test]
fn batched_and_broadcast_operands() {
    check(Matmul::default(), &[3, 21, 14], &[3, 14, 9], false, 70);
    check(Matmul::linear(), &[2, 3, 21, 14], &[9, 14], true, 71);
    check(Matmul::default(), &[13, 6], &[4, 6, 11], false, 72);
}

#[test]
fn transposed_a() {
    let mm = Matmul {
        trans_a: true,
        ..Matmul::default()
    };
    check(mm, &[13, 21], &[13, 8], false, 110);
    check(
        Matmul {
            trans_b: true,
            ..mm
        },
        &[2, 16, 9],
        &[2, 12, 16],
        true,
        111,
    );
}

#[test]
fn empty_inner_dimension_gives_bias() {
    check(Matmul::linear(), &[3, 0], &[5, 0], true, 80);
}

#[test]
fn shape_errors_are_clear() {
    let c = ctx();
    let a = random(&[3, 4], 1).to_gpu(c).unwrap();
    let b = random(&[5, 6], 2).to_gpu(c).unwrap();
    let e = Matmul::default().forward(c, &a, &b, None).unwrap_err();
    assert!(e.to_string().contains("inner dimensions"), "{e}");
}

#[test]
fn loop_budget_is_an_error_on_cpu_adapters_only() {
    let c = ctx();
    // The scalar kernel loops once per K: 70,000 exceeds llvmpipe's budget.
    let a = splatting_tapir::Tensor::zeros(c, &[1, 70_000]).unwrap();
    let b = splatting_tapir::Tensor::zeros(c, &[70_000, 1]).unwrap();
    let r = Matmul::default().forward(c, &a, &b, None);
    match c.adapter_class() {
        splatting_tapir::gpu::AdapterClass::Cpu => {
            let e = r.unwrap_err().to_string();
            // The message names llvmpipe's limit and the kernel that ran.
            assert!(e.contains("llvmpipe") && e.contains("matmul ("), "{e}");
        }
        // A GPU runs it (a 1 x 1 result of zeros).
        splatting_tapir::gpu::AdapterClass::Gpu => {
            assert_eq!(r.unwrap().to_vec(c).unwrap(), vec![0.0]);
        }
    }
    // The tiled kernel (a GPU's default) runs 25 iterations per 16-deep K
    // step: K = 48,000 is 75,000 of them, past the budget although K / 4 is
    // not. Found by the GPU-kernel pass (SPLATTING_TAPIR_KERNELS=gpu), where
    // it gave NaN instead of an error.
    let a = splatting_tapir::Tensor::full(c, &[1, 48_000], 1.0).unwrap();
    let b = splatting_tapir::Tensor::full(c, &[48_000, 1], 0.5).unwrap();
    let tiled = Matmul {
        kernel: Some(MatmulKernel::Tiled {
            wg_x: 16,
            wg_y: 16,
            bk: 16,
        }),
        ..Matmul::default()
    };
    match (c.adapter_class(), tiled.forward(c, &a, &b, None)) {
        (splatting_tapir::gpu::AdapterClass::Cpu, r) => {
            let e = r.unwrap_err().to_string();
            assert!(e.contains("llvmpipe") && e.contains("Tiled"), "{e}");
        }
        (splatting_tapir::gpu::AdapterClass::Gpu, r) => {
            assert_eq!(r.unwrap().to_vec(c).unwrap(), vec![24_000.0]);
        }
    }
}
