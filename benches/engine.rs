//! Engine benchmarks: GFLOP/s of the kernels the networks spend their time in.
//!
//! `cargo bench --bench engine` prints a Markdown table (BENCHMARKS.md has the
//! numbers and the PyTorch peer from `tools/bench_torch.py`). Each case is
//! warmed up once, then timed `REPS` times with a full GPU sync before the
//! clock stops; the median is reported. `BENCH_ALL_KERNELS=1` also times
//! every matmul variant, not just the one chosen for the adapter.

use std::time::Instant;

use splatting_tapir::gpu::{ContextOptions, GpuContext, Tensor};
use splatting_tapir::ops::attention::AttentionKernel;
use splatting_tapir::ops::matmul::MatmulKernel;
use splatting_tapir::ops::{Attention, Conv2d, Matmul};

const REPS: usize = 7;

fn tensor(ctx: &GpuContext, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    Tensor::from_slice(ctx, &data, shape).expect("upload")
}

/// Median seconds per run after one warm-up run.
fn time(ctx: &GpuContext, mut f: impl FnMut()) -> f64 {
    f();
    ctx.sync().expect("sync");
    let mut samples: Vec<f64> = (0..REPS)
        .map(|_| {
            let t = Instant::now();
            f();
            ctx.sync().expect("sync");
            t.elapsed().as_secs_f64()
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[REPS / 2]
}

fn row(case: &str, shape: &str, kernel: &str, secs: f64, flops: f64) {
    println!(
        "| {case} | {shape} | {kernel} | {:.1} | {:.1} |",
        secs * 1e3,
        flops / secs / 1e9
    );
}

fn main() {
    let ctx = GpuContext::new(&ContextOptions::default()).expect("a GPU adapter");
    println!("{}\n", ctx.describe());
    println!("| case | shape | kernel | ms | GFLOP/s |");
    println!("|---|---|---|---:|---:|");
    let chosen = MatmulKernel::for_class(ctx.adapter_class());
    let kernels = if std::env::var_os("BENCH_ALL_KERNELS").is_some() {
        vec![
            chosen,
            MatmulKernel::Subgroup8,
            MatmulKernel::Register { wg_x: 8, wg_y: 8 },
            MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 },
            MatmulKernel::Tiled {
                wg_x: 16,
                wg_y: 16,
                bk: 16,
            },
        ]
    } else {
        vec![chosen]
    };
    for &(case, m, k, n, trans_b) in &[
        ("matmul", 1024, 1024, 1024, false),
        ("matmul, B transposed", 1024, 1024, 1024, true),
        ("ViT-S qkv", 1370, 384, 1152, true),
        ("ViT-S MLP fc1", 1370, 384, 1536, true),
        ("ViT-S MLP fc2", 1370, 1536, 384, true),
    ] {
        let a = tensor(&ctx, &[m, k]);
        let b_shape = if trans_b { [n, k] } else { [k, n] };
        let b = tensor(&ctx, &b_shape);
        for &kernel in &kernels {
            let mm = Matmul {
                trans_b,
                kernel: Some(kernel),
                ..Matmul::default()
            };
            let s = time(&ctx, || {
                mm.forward(&ctx, &a, &b, None).expect("matmul");
            });
            let shape = format!("{m}x{k}x{n}");
            row(
                case,
                &shape,
                &format!("{kernel:?}"),
                s,
                2.0 * (m * n * k) as f64,
            );
        }
    }

    let (c, hw) = (128, 64);
    let x = tensor(&ctx, &[1, c, hw, hw]);
    let w = tensor(&ctx, &[c, c, 3, 3]);
    let bias = tensor(&ctx, &[c]);
    let conv = Conv2d::new(1, 1);
    let flops = 2.0 * (c * c * 9 * hw * hw) as f64;
    let s = time(&ctx, || {
        conv.forward(&ctx, &x, &w, Some(&bias)).expect("conv");
    });
    row(
        "conv2d 3x3",
        "1x128x64x64 -> 128",
        "im2col + matmul",
        s,
        flops,
    );
    let s = time(&ctx, || {
        conv.forward_direct(&ctx, &x, &w, Some(&bias))
            .expect("conv");
    });
    row("conv2d 3x3", "1x128x64x64 -> 128", "direct", s, flops);

    let (tokens, heads, d) = (1370, 6, 64);
    let qkv = tensor(&ctx, &[1, tokens, 3 * heads * d]);
    let flops = 4.0 * (tokens * tokens * heads * d) as f64;
    for kernel in [AttentionKernel::MatmulTiles, AttentionKernel::Flash] {
        let attn = Attention {
            kernel: Some(kernel),
            ..Attention::new(heads)
        };
        let s = time(&ctx, || {
            attn.forward_fused(&ctx, &qkv).expect("attention");
        });
        row(
            "attention",
            "1370 tok x 6 heads x 64",
            &format!("{kernel:?}"),
            s,
            flops,
        );
    }
}
