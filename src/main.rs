//! The `splatting-tapir` command line.

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use splatting_tapir::eval::plot::write_plot;
use splatting_tapir::eval::trajectory::write_atomically;
use splatting_tapir::eval::{
    absolute_error, align, relative_error, Alignment, ErrorStats, Trajectory,
};
use splatting_tapir::gpu::{ContextOptions, GpuContext};
use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};

mod cli;

/// Video to camera poses, point cloud and 3D Gaussian Splatting on the GPU.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the GPU adapter the engine picks, its limits and features.
    Info,
    /// Run every kernel family on the GPU and compare with the CPU reference.
    Selftest,
    /// Depth maps for an image or a folder of frames (Depth-Anything V1/V2).
    Depth(cli::depth::DepthArgs),
    /// Point tracks through a folder of frames or a video (TAPIR / BootsTAPIR).
    Track(cli::track::TrackArgs),
    /// Render a synthetic RGB-D sequence with known poses (TUM layout).
    Synth {
        /// textured-room, textureless-room, forward or orbit.
        #[arg(long, value_parser = SceneKind::from_str)]
        scene: SceneKind,
        /// Number of frames.
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// Image width.
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Image height.
        #[arg(long, default_value_t = 480)]
        height: u32,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Render through a distorting lens (recorded in calibration.txt).
        #[arg(long)]
        distortion: bool,
        /// Also write depth_corrupted/ (scale error, smooth bias, noise).
        #[arg(long)]
        corrupt_depth: bool,
    },
    /// Compare an estimated trajectory with ground truth (APE and RPE, as evo computes them).
    Eval {
        /// Ground-truth trajectory (TUM, or KITTI poses).
        #[arg(long)]
        gt: PathBuf,
        /// Estimated trajectory, same format rules; poses are associated to
        /// the ground truth by timestamp.
        #[arg(long)]
        est: PathBuf,
        /// Largest timestamp difference (seconds) for associating poses.
        #[arg(long, default_value_t = splatting_tapir::datasets::tum::DEFAULT_MAX_DIFFERENCE)]
        max_diff: f64,
        /// Alignment before comparing: none, se3, or sim3 (monocular estimates).
        #[arg(long, default_value = "sim3", value_parser = parse_alignment)]
        align: Alignment,
        /// Frame distance of the relative pose error.
        #[arg(long, default_value_t = 1)]
        delta: usize,
        /// Where to write the JSON report (default: next to --est, `.eval.json`).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Where to write the figure (default: next to --est, `.eval.png`).
        #[arg(long)]
        plot: Option<PathBuf>,
    },
}

fn parse_alignment(s: &str) -> Result<Alignment, String> {
    match s {
        "none" => Ok(Alignment::None),
        "se3" => Ok(Alignment::Se3),
        "sim3" => Ok(Alignment::Sim3),
        other => Err(format!("'{other}': expected none, se3 or sim3")),
    }
}

fn stats_json(s: &ErrorStats) -> serde_json::Value {
    serde_json::json!({
        "rmse": s.rmse, "mean": s.mean, "median": s.median, "std": s.std,
        "min": s.min, "max": s.max, "sse": s.sse,
    })
}

fn eval(
    gt: &Path,
    est: &Path,
    alignment: Alignment,
    max_diff: f64,
    delta: usize,
    json: Option<PathBuf>,
    plot: Option<PathBuf>,
) -> anyhow::Result<()> {
    let full_reference = Trajectory::read_any(gt)?;
    let full_estimate = Trajectory::read_any(est)?;
    let (reference, estimate) = full_reference.associate(&full_estimate, max_diff);
    if reference.len() < 3 {
        bail!(
            "only {} of {} ground-truth and {} estimated poses have timestamps within {max_diff} s of each other; check the files or raise --max-diff",
            reference.len(),
            full_reference.len(),
            full_estimate.len()
        );
    }
    let ape = absolute_error(&reference, &estimate, alignment)?;
    let aligned = align(&reference, &estimate, alignment)?;
    let rpe = relative_error(&reference, &aligned, delta)?;
    println!(
        "{} poses associated ({} in ground truth, {} estimated, max difference {max_diff} s), alignment {alignment:?}\n",
        reference.len(),
        full_reference.len(),
        full_estimate.len()
    );
    println!(
        "{:<24} {:>10} {:>10} {:>10} {:>10}",
        "metric", "rmse", "mean", "median", "max"
    );
    for (name, s) in [
        ("ATE translation (m)", &ape.translation_stats),
        ("ATE rotation (deg)", &ape.rotation_stats),
        ("RPE translation (m)", &rpe.translation_stats),
        ("RPE rotation (deg)", &rpe.rotation_stats),
    ] {
        println!(
            "{name:<24} {:>10.5} {:>10.5} {:>10.5} {:>10.5}",
            s.rmse, s.mean, s.median, s.max
        );
    }
    let report = serde_json::json!({
        "ground_truth": gt, "estimate": est, "poses": reference.len(),
        "alignment": format!("{alignment:?}"), "rpe_delta_frames": delta,
        "max_diff_s": max_diff, "ground_truth_poses": full_reference.len(),
        "estimated_poses": full_estimate.len(),
        "ate_translation": stats_json(&ape.translation_stats),
        "ate_rotation_deg": stats_json(&ape.rotation_stats),
        "rpe_translation": stats_json(&rpe.translation_stats),
        "rpe_rotation_deg": stats_json(&rpe.rotation_stats),
        "ate_translation_per_pose": ape.translation,
    });
    let out = json.unwrap_or_else(|| est.with_extension("eval.json"));
    write_atomically(&out, serde_json::to_string_pretty(&report)?.as_bytes())?;
    println!("\nreport: {}", out.display());
    let figure = plot.unwrap_or_else(|| est.with_extension("eval.png"));
    let title = format!(
        "{} vs {} ({alignment:?} alignment): ATE rmse {:.4} m",
        est.file_name().unwrap_or_default().to_string_lossy(),
        gt.file_name().unwrap_or_default().to_string_lossy(),
        ape.translation_stats.rmse
    );
    write_plot(&figure, &reference, &aligned, &ape.translation, &title)?;
    println!("figure: {}", figure.display());
    Ok(())
}

fn main() -> anyhow::Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    let gpu = || GpuContext::new(&ContextOptions::default()).context("creating the GPU context");
    match cli.command {
        Command::Info => println!("{}", gpu()?.describe()),
        Command::Depth(args) => cli::depth::run(&gpu()?, args)?,
        Command::Track(args) => cli::track::run(&gpu()?, args)?,
        Command::Eval {
            gt,
            est,
            align,
            max_diff,
            delta,
            json,
            plot,
        } => eval(&gt, &est, align, max_diff, delta, json, plot)?,
        Command::Synth {
            scene,
            frames,
            width,
            height,
            out,
            distortion,
            corrupt_depth,
        } => {
            let options = SynthOptions {
                scene,
                frames,
                width,
                height,
                distortion,
                corrupt_depth,
            };
            let start = std::time::Instant::now();
            let summary = write_sequence(&out, &options)?;
            println!(
                "{frames} frames {width}x{height} of {scene:?} written to {} in {:.1} s",
                summary.root.display(),
                start.elapsed().as_secs_f64()
            );
        }
        Command::Selftest => {
            let ctx = gpu()?;
            println!("{}\n", ctx.describe());
            let checks = splatting_tapir::selftest::run(&ctx)?;
            println!(
                "{:<40} {:>12} {:>10}  result",
                "kernel", "rel. error", "GPU ms"
            );
            for c in &checks {
                let verdict = if c.passed() { "ok" } else { "FAILED" };
                println!(
                    "{:<40} {:>12.2e} {:>10.1}  {verdict}",
                    c.name, c.rel_error, c.gpu_ms
                );
            }
            let failed = checks.iter().filter(|c| !c.passed()).count();
            if failed > 0 {
                bail!(
                    "{failed} of {} kernel checks exceeded the 1e-4 tolerance",
                    checks.len()
                );
            }
            println!("\nall {} kernel checks passed", checks.len());
        }
    }
    Ok(())
}
