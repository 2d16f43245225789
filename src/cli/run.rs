//! `splatting-tapir run`: the method end to end on a TUM RGB-D folder
//! (KLT tracks, the sensor's depth, lifting, SIM-Sync, splats), and
//! `splatting-tapir demo`: the same on a synthetic room rendered first.

use std::path::{Path, PathBuf};

use anyhow::Context;

use splatting_tapir::geometry::Trajectory;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::run::{run as run_pipeline, RunOptions, RunReport, Until};
use splatting_tapir::splat::path::fly_through;
use splatting_tapir::splat::{ply, Rasterizer, RenderOptions, Splats};
use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};

/// Where a run stops, as the command line names it.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum UntilArg {
    /// After the tracks.
    Tracks,
    /// After the depth maps.
    Depth,
    /// After the poses and the point cloud.
    Poses,
    /// Everything, splats included.
    Splats,
}

impl From<UntilArg> for Until {
    fn from(u: UntilArg) -> Self {
        match u {
            UntilArg::Tracks => Until::Tracks,
            UntilArg::Depth => Until::Depth,
            UntilArg::Poses => Until::Poses,
            UntilArg::Splats => Until::Splats,
        }
    }
}

/// Options of the `run` command.
#[derive(clap::Args)]
pub struct RunArgs {
    /// A TUM RGB-D folder (rgb.txt, depth.txt, calibration.txt; groundtruth.txt, if
    /// present, is used only for the report).
    input: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Tracked points (Shi-Tomasi corners on every 20th frame).
    #[arg(long, default_value_t = 5000)]
    points: usize,
    /// Last stage to run.
    #[arg(long, value_enum, default_value_t = UntilArg::Splats)]
    until: UntilArg,
    /// Splat training steps.
    #[arg(long, default_value_t = 7000)]
    iterations: usize,
    /// At most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Skip the fly-through video.
    #[arg(long)]
    no_video: bool,
    /// SIM-Sync's view graph: partners per frame (0: every pair sharing enough tracks).
    #[arg(long, default_value_t = 8)]
    neighbours: usize,
    /// GNC's noise bound: the largest residual of an inlier, metres.
    #[arg(long, default_value_t = 0.01)]
    noise_bound: f64,
}

fn print_report(report: &RunReport, out: &Path) {
    println!("\n{} frames, {} posed", report.frames, report.posed);
    if let Some((a, l)) = report.ate {
        println!(
            "ATE (Sim(3)-aligned) {a:.4} m = {:.3} % of the {l:.2} m path",
            100.0 * a / l
        );
    }
    if let Some((r, t)) = report.rpe10 {
        println!("RPE over 10 frames: rotation {r:.4} deg, translation {t:.4} m");
    }
    if let Some((lm, _, c)) = report.certificate {
        println!(
            "SIM-Sync certificate: λ_min {lm:.3e}, {}",
            if c {
                "certified optimal"
            } else {
                "not certified"
            }
        );
    }
    if let Some((p, s)) = report.splat_quality {
        println!(
            "splats: {} ; held-out PSNR {p:.2} dB, SSIM {s:.4}",
            report.splats
        );
    }
    for (stage, s) in &report.seconds {
        println!("  {stage:<8} {s:8.1} s");
    }
    println!("outputs in {} (report.json, trajectory.txt, sparse/0, transforms.json, points.ply, splats.ply, renders/)", out.display());
}

fn fly(ctx: &GpuContext, input: &Path, out: &Path) -> anyhow::Result<()> {
    let data = splatting_tapir::datasets::TumDataset::open(input)?;
    let trajectory = Trajectory::read_tum(out.join("trajectory.txt"))?;
    let host = ply::read_ply(&out.join("splats.ply"))?;
    let splats = Splats::upload(ctx, &host)?;
    let rast = Rasterizer::new(ctx, RenderOptions::default());
    let path = fly_through(&trajectory.poses, 120);
    super::render::write_video(
        ctx,
        &rast,
        &splats,
        &data.camera.pinhole(),
        &path,
        &out.join("flythrough.mp4"),
    )
}

/// Runs the `run` command.
pub fn run(ctx: &GpuContext, a: RunArgs) -> anyhow::Result<()> {
    let options = RunOptions {
        points: a.points,
        until: a.until.into(),
        splat_iterations: a.iterations,
        max_frames: a.max_frames,
        neighbours: (a.neighbours > 0).then_some(a.neighbours),
        noise_bound: a.noise_bound,
        ..RunOptions::default()
    };
    let report = run_pipeline(ctx, &a.input, &a.out, &options, &mut |line| {
        eprintln!("{line}")
    })?;
    if options.until == Until::Splats && !a.no_video {
        if let Err(e) = fly(ctx, &a.input, &a.out) {
            eprintln!("no fly-through: {e:#}");
        }
    }
    print_report(&report, &a.out);
    Ok(())
}

/// Options of the `demo` command.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "demo")]
    out: PathBuf,
}

/// Runs the `demo` command: a synthetic textured room with known poses and
/// exact depth, through the whole weight-free pipeline.
pub fn demo(ctx: &GpuContext, a: DemoArgs) -> anyhow::Result<()> {
    let data = a.out.join("input");
    let synth = SynthOptions {
        scene: SceneKind::TexturedRoom,
        frames: 40,
        width: 160,
        height: 120,
        distortion: false,
        corrupt_depth: false,
    };
    println!(
        "rendering a synthetic room ({} frames, {}x{}) into {}",
        synth.frames,
        synth.width,
        synth.height,
        data.display()
    );
    write_sequence(&data, &synth).context("rendering the demo scene")?;
    let options = RunOptions {
        points: 600,
        splat_iterations: 300,
        sh_degree: 1,
        ..RunOptions::default()
    };
    let results = a.out.join("results");
    let report = run_pipeline(ctx, &data, &results, &options, &mut |line| {
        eprintln!("{line}")
    })?;
    if let Err(e) = fly(ctx, &data, &results) {
        eprintln!("no fly-through: {e:#}");
    }
    print_report(&report, &results);
    Ok(())
}
