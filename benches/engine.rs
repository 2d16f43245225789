//! Engine benchmarks: GFLOP/s of the kernels the networks spend their time in.
//!
//! `cargo bench --bench engine` prints a Markdown table (see BENCHMARKS.md).
//! Each case is warmed up, then timed over repeated runs with a full GPU
//! sync before the clock stops.

use std::time::Instant;

use splatting_tapir::gpu::{ContextOptions, GpuContext, Tensor};
use splatting_tapir::ops::matmul::MatmulKernel;
use splatting_tapir::ops::Matmul;

fn tensor(ctx: &GpuContext, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect();
    Tensor::from_slice(ctx, &data, shape).expect("upload")
}

/// Seconds per run: the median of `reps` timed batches after one warm-up.
fn time(ctx: &GpuContext, reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    ctx.sync().expect("sync");
    let mut samples = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        f();
        ctx.sync().expect("sync");
        samples.push(t.elapsed().as_secs_f64());
    }
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

fn main() {
    let ctx = GpuContext::new(&ContextOptions::default()).expect("a GPU adapter");
    println!("{}\n", ctx.describe());
    println!("| case | shape | kernel | ms | GFLOP/s |");
    println!("|---|---|---|---:|---:|");
    let kernels: Vec<MatmulKernel> = match std::env::var("MATMUL_KERNELS").ok().as_deref() {
        Some("all") => vec![
            MatmulKernel::Register { wg_x: 8, wg_y: 8 },
            MatmulKernel::Vec4 { wg_x: 8, wg_y: 8 },
            MatmulKernel::Subgroup8,
            MatmulKernel::Tiled {
                wg_x: 8,
                wg_y: 8,
                bk: 16,
            },
        ],
        _ => vec![MatmulKernel::for_class(ctx.adapter_class())],
    };
    for &(name, m, k, n, trans_b) in &[
        ("matmul", 1024, 1024, 1024, false),
        ("matmul (B transposed)", 1024, 1024, 1024, true),
        ("ViT-S MLP fc1", 1370, 384, 1536, true),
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
            let s = time(&ctx, 5, || {
                mm.forward(&ctx, &a, &b, None).expect("matmul");
            });
            let flops = 2.0 * (m * n * k) as f64;
            println!(
                "| {name} | {m}x{k}x{n} | {kernel:?} | {:.1} | {:.1} |",
                s * 1e3,
                flops / s / 1e9
            );
        }
    }
}
