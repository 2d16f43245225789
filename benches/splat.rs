//! The splat trainer's cost: milliseconds per training step (render, loss,
//! backward, Adam) and per forward-only render, on random scenes of
//! `SPLAT_COUNTS` splats (default 100000,500000) at `SPLAT_SIZE` (default
//! 640x480), SH degree 3, with the per-kernel profile of one step and the
//! compositing backward's variants and the loss's layouts timed side by
//! side on the first scene.
//! `cargo bench --bench splat`.

mod common;

use std::time::Instant;

use glam::DVec3;
use splatting_tapir::geometry::{Camera, Pose};
use splatting_tapir::gpu::{ContextOptions, GpuContext, KernelTime, Tensor};
use splatting_tapir::splat::loss::{PhotometricLoss, SsimLayout, Target};
use splatting_tapir::splat::train::{TrainConfig, Trainer};
use splatting_tapir::splat::{Atomics, Layout, Rasterizer, RenderOptions, SplatCamera, Splats};

fn main() {
    let ctx = GpuContext::new(&ContextOptions::default()).expect("GPU context");
    println!("{}\n", ctx.describe());
    let counts: Vec<usize> = std::env::var("SPLAT_COUNTS")
        .unwrap_or_else(|_| "100000,500000".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let (w, h) = common::env_size("SPLAT_SIZE", (640, 480));
    let intrinsics = Camera::from_fov(w, h, 60.0);
    let camera = SplatCamera::from_camera(
        &intrinsics,
        &Pose::look_at(
            DVec3::ZERO,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.0, -1.0, 0.0),
        ),
    );
    let target = Target::upload(
        &ctx,
        &image::RgbImage::from_pixel(w, h, image::Rgb([128, 100, 60])),
    )
    .expect("target");
    println!("| splats | image | render ms | step ms | intersections | bytes/splat |");
    println!("|---|---|---|---|---|---|");
    for &n in &counts {
        let host = common::scene(n, 1, (1.0, 0.75));
        let splats = Splats::upload(&ctx, &host).expect("upload");
        let rast = Rasterizer::new(&ctx, RenderOptions::default());
        let _ = rast.render(&ctx, &splats, &camera).expect("warm-up");
        ctx.sync().expect("sync");
        let t = Instant::now();
        let r = rast.render(&ctx, &splats, &camera).expect("render");
        ctx.sync().expect("sync");
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut trainer = Trainer::new(&ctx, &host, 5.0, TrainConfig::default()).expect("trainer");
        trainer
            .step(&ctx, &camera, &target, false)
            .expect("warm-up step");
        ctx.sync().expect("sync");
        let steps = 3;
        let t = Instant::now();
        for _ in 0..steps {
            trainer.step(&ctx, &camera, &target, false).expect("step");
        }
        ctx.sync().expect("sync");
        let step_ms = t.elapsed().as_secs_f64() * 1e3 / steps as f64;
        // Parameters 59 floats, Adam 2 x 59, gradients 59, projected 12 + 10, stats 3.
        let bytes = 4 * (59 * 4 + 22 + 3);
        println!(
            "| {n} | {w}x{h} | {render_ms:.0} | {step_ms:.0} | {} | {bytes} |",
            r.intersections
        );
        if n == counts[0] {
            ctx.set_kernel_profiling(true);
            trainer
                .step(&ctx, &camera, &target, false)
                .expect("profiled step");
            let times: Vec<KernelTime> = ctx.kernel_profile();
            ctx.set_kernel_profiling(false);
            println!(
                "\nper-kernel profile of one step with {n} splats:\n{}",
                KernelTime::table(&times)
            );
            backward_variants(&ctx, &rast, &splats, &camera, &target);
            loss_layouts(&ctx, &rast, &splats, &camera, &target);
        }
    }
}

/// The whole render once per layout, then the compositing backward alone
/// (and the projection's backward after it) once per (layout, atomics)
/// variant the adapter can run, on the same render and upstream gradient:
/// the ratios between them measured in one run.
fn backward_variants(
    ctx: &GpuContext,
    rast: &Rasterizer,
    splats: &Splats,
    camera: &SplatCamera,
    target: &Target,
) {
    println!("| layout | render ms (mean of 3) |\n|---|---|");
    for layout in [Layout::PerPixel, Layout::Strips] {
        let r = Rasterizer { layout, ..*rast };
        let ms = mean_of_3(ctx, || {
            let _ = r.render(ctx, splats, camera).expect("render");
        });
        let chosen = if layout == rast.layout {
            " (chosen)"
        } else {
            ""
        };
        println!("| {layout:?}{chosen} | {ms:.0} |");
    }
    println!();
    let f = ctx.features();
    let mut atomics = vec![Atomics::CompareExchange];
    if f.f32_atomics {
        atomics.push(Atomics::Native);
        if f.subgroups {
            atomics.push(Atomics::Subgroup);
        }
    }
    let px = camera.size.pixels();
    let v: Vec<f32> = (0..px * 5)
        .map(|i| splatting_tapir::seeded::unit_f32(7, i as u64) - 0.5)
        .collect();
    let v = Tensor::from_slice(ctx, &v, &[px, 5]).expect("upstream gradient");
    println!("| backward (layout, atomics) | ms (mean of 3) |\n|---|---|");
    for layout in [Layout::PerPixel, Layout::Strips] {
        for &atomics in &atomics {
            let r = Rasterizer {
                layout,
                atomics,
                ..*rast
            };
            let render = r.render(ctx, splats, camera).expect("render");
            let ms = mean_of_3(ctx, || {
                let _ = r
                    .backward(ctx, splats, camera, &render, &v)
                    .expect("backward");
            });
            let chosen = if (layout, atomics) == (rast.layout, rast.atomics) {
                " (chosen)"
            } else {
                ""
            };
            println!("| {layout:?}, {atomics:?}{chosen} | {ms:.0} |");
        }
    }
    // The chosen variant once more on the upstream gradient a training step
    // gives it: the loss's, against a uniform target.
    let render = rast.render(ctx, splats, camera).expect("render");
    let v = PhotometricLoss::default()
        .forward(ctx, &render.rgb, target)
        .expect("loss")
        .v_image;
    let ms = mean_of_3(ctx, || {
        let _ = rast
            .backward(ctx, splats, camera, &render, &v)
            .expect("backward");
    });
    println!(
        "| {:?}, {:?} (chosen), the loss's gradient | {ms:.0} |",
        rast.layout, rast.atomics
    );
}

/// The photometric loss (L1 + SSIM and its gradient: four separable
/// passes) once per layout on the same render and target.
fn loss_layouts(
    ctx: &GpuContext,
    rast: &Rasterizer,
    splats: &Splats,
    camera: &SplatCamera,
    target: &Target,
) {
    let render = rast.render(ctx, splats, camera).expect("render");
    let loss = PhotometricLoss::default();
    let chosen = SsimLayout::for_context(ctx);
    println!("\n| loss layout | ms (mean of 3) |\n|---|---|");
    for layout in [SsimLayout::PerPixel, SsimLayout::Runs] {
        let ms = mean_of_3(ctx, || {
            let _ = loss
                .forward_in(ctx, &render.rgb, target, layout)
                .expect("loss");
        });
        let mark = if layout == chosen { " (chosen)" } else { "" };
        println!("| {layout:?}{mark} | {ms:.0} |");
    }
}

/// Milliseconds per call of `f`, the mean of 3 after a warm-up, each run
/// ended by a GPU sync.
fn mean_of_3(ctx: &GpuContext, mut f: impl FnMut()) -> f64 {
    f();
    ctx.sync().expect("sync");
    let t = Instant::now();
    for _ in 0..3 {
        f();
    }
    ctx.sync().expect("sync");
    t.elapsed().as_secs_f64() * 1e3 / 3.0
}
