//! `splatting-tapir eval`: an estimated trajectory against ground truth
//! (APE and RPE as evo computes them), a table, a JSON report and a figure.

use std::path::PathBuf;

use anyhow::bail;

use splatting_tapir::eval::plot::write_plot;
use splatting_tapir::eval::{absolute_error, align, relative_error, Alignment, ErrorStats};
use splatting_tapir::fileio::write_atomically;
use splatting_tapir::geometry::Trajectory;

/// Alignment before comparing, as the command line names it.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Align {
    /// None.
    None,
    /// Rotation and translation.
    Se3,
    /// Rotation, translation and scale (monocular estimates).
    Sim3,
}

impl From<Align> for Alignment {
    fn from(a: Align) -> Self {
        match a {
            Align::None => Alignment::None,
            Align::Se3 => Alignment::Se3,
            Align::Sim3 => Alignment::Sim3,
        }
    }
}

/// Options of the `eval` command.
#[derive(clap::Args)]
pub struct EvalArgs {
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
    /// Alignment before comparing.
    #[arg(long, value_enum, default_value_t = Align::Sim3)]
    align: Align,
    /// Frame distance of the relative pose error.
    #[arg(long, default_value_t = 1)]
    delta: usize,
    /// Where to write the JSON report (default: next to --est, `.eval.json`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Where to write the figure (default: next to --est, `.eval.png`).
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn stats_json(s: &ErrorStats) -> serde_json::Value {
    serde_json::json!({
        "rmse": s.rmse, "mean": s.mean, "median": s.median, "std": s.std,
        "min": s.min, "max": s.max, "sse": s.sse,
    })
}

/// Runs the command.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let EvalArgs {
        gt,
        est,
        max_diff,
        align: alignment,
        delta,
        json,
        plot,
    } = a;
    let (gt, est, alignment) = (gt.as_path(), est.as_path(), Alignment::from(alignment));
    let full_reference = Trajectory::read_any(gt)?;
    let full_estimate = Trajectory::read_any(est)?;
    for (path, t) in [(gt, &full_reference), (est, &full_estimate)] {
        if t.len() < 3 {
            bail!(
                "{}: {} poses; ATE and RPE need at least 3 (an alignment is defined by 3)",
                path.display(),
                t.len()
            );
        }
    }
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
    let report = serde_json::json!({
        "ground_truth": gt, "estimate": est, "poses": reference.len(),
        "alignment": format!("{alignment:?}"), "rpe_delta_frames": delta, "rpe_pairs": rpe.translation.len(),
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
    let figure = plot.unwrap_or_else(|| est.with_extension("eval.png"));
    let title = format!(
        "{} vs {} ({alignment:?} alignment): ATE rmse {:.4} m",
        est.file_name().unwrap_or_default().to_string_lossy(),
        gt.file_name().unwrap_or_default().to_string_lossy(),
        ape.translation_stats.rmse
    );
    write_plot(&figure, &reference, &aligned, &ape.translation, &title)?;
    say!(
        "{} poses associated ({} in ground truth, {} estimated, max difference {max_diff} s), alignment {alignment:?}\n",
        reference.len(),
        full_reference.len(),
        full_estimate.len()
    );
    say!(
        "{:<24} {:>10} {:>10} {:>10} {:>10} {:>8}",
        "metric",
        "rmse",
        "mean",
        "median",
        "max",
        "over"
    );
    let (poses, pairs) = (ape.translation.len(), rpe.translation.len());
    for (name, s, n, unit) in [
        (
            "ATE translation (m)",
            &ape.translation_stats,
            poses,
            "poses",
        ),
        ("ATE rotation (deg)", &ape.rotation_stats, poses, "poses"),
        (
            "RPE translation (m)",
            &rpe.translation_stats,
            pairs,
            "pairs",
        ),
        ("RPE rotation (deg)", &rpe.rotation_stats, pairs, "pairs"),
    ] {
        say!(
            "{name:<24} {:>10.5} {:>10.5} {:>10.5} {:>10.5} {n:>3} {unit}",
            s.rmse,
            s.mean,
            s.median,
            s.max
        );
    }
    say!("\nreport: {}", out.display());
    say!("figure: {}", figure.display());
    Ok(())
}
