//! `splatting-tapir eval`: an estimated trajectory against ground truth
//! (APE and RPE as evo computes them), a table, a JSON report and a figure.

use std::path::PathBuf;

use splatting_tapir::eval::Alignment;
use splatting_tapir::pipeline::scores::{score_trajectory, TrajectoryScoreOptions};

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
    #[arg(long, value_enum, default_value_t = Alignment::Sim3)]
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
}

/// Runs the command.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let options = TrajectoryScoreOptions {
        max_diff: a.max_diff,
        alignment: a.align,
        delta: a.delta,
        json: a.json,
        plot: a.plot,
    };
    say!("{}", score_trajectory(&a.gt, &a.est, &options)?.table);
    Ok(())
}
