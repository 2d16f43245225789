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

    let (secs, flops) = fma_ceiling(&ctx);
    row(
        "FMA ceiling",
        "12 chains x 8 unrolled, no loads",
        "fma_peak",
        secs,
        flops,
    );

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

/// Register-only FMA throughput: 12 independent chains per invocation, 8 times
/// unrolled, no memory traffic. This is the most any kernel can reach on the
/// adapter (on llvmpipe: the AVX2 FMA units minus its per-iteration loop
/// bookkeeping), the yardstick for the matmul rows above.
const FMA_PEAK_WGSL: &str = "
@group(0) @binding(0) var<storage, read_write> out: array<f32>;
override ITERS: u32 = 256u;
@compute @workgroup_size(64)
fn fma_peak(@builtin(global_invocation_id) g: vec3<u32>) {
    let x = 0.999 + f32(g.x) * 1e-9;
    let y = 1e-7;
    var c0 = x; var c1 = x + 1.0; var c2 = x + 2.0; var c3 = x + 3.0;
    var c4 = x + 4.0; var c5 = x + 5.0; var c6 = x + 6.0; var c7 = x + 7.0;
    var c8 = x + 8.0; var c9 = x + 9.0; var c10 = x + 10.0; var c11 = x + 11.0;
    for (var i = 0u; i < ITERS; i++) {
//#unroll U 8
        c0 = fma(c0, x, y); c1 = fma(c1, x, y); c2 = fma(c2, x, y); c3 = fma(c3, x, y);
        c4 = fma(c4, x, y); c5 = fma(c5, x, y); c6 = fma(c6, x, y); c7 = fma(c7, x, y);
        c8 = fma(c8, x, y); c9 = fma(c9, x, y); c10 = fma(c10, x, y); c11 = fma(c11, x, y);
//#end
    }
    out[g.x] = c0 + c1 + c2 + c3 + c4 + c5 + c6 + c7 + c8 + c9 + c10 + c11;
}
";

/// Seconds and FLOPs of one [`FMA_PEAK_WGSL`] dispatch over 262,144 invocations.
fn fma_ceiling(ctx: &GpuContext) -> (f64, f64) {
    let (groups, iters) = (4096u32, 256u32);
    let source = splatting_tapir::gpu::pipeline::expand_unrolls("bench/fma_peak", FMA_PEAK_WGSL)
        .expect("unroll");
    let device = ctx.device();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("fma_peak"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("fma_peak"),
        layout: None,
        module: &module,
        entry_point: Some("fma_peak"),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &[("ITERS", f64::from(iters))],
            ..Default::default()
        },
        cache: None,
    });
    let out = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("fma_peak out"),
        size: u64::from(groups) * 64 * 4,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: out.as_entire_binding(),
        }],
    });
    let secs = time(ctx, || {
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(groups, 1, 1);
        }
        ctx.queue().submit([enc.finish()]);
    });
    let flops = 2.0 * 12.0 * 8.0 * f64::from(iters) * f64::from(groups) * 64.0;
    (secs, flops)
}
