//! `splatting-tapir eval-tracks`: tracks scored against the ground truth of
//! a TUM RGB-D folder with exact depth and poses (the `synth` scenes) with
//! TAP-Vid's metrics; a table and a JSON report beside the tracks.

use std::path::PathBuf;

use splatting_tapir::eval::tracks::QueryMode;
use splatting_tapir::pipeline::scores::{score_tracks, TrackScoreOptions};

/// Options of the `eval-tracks` command.
#[derive(clap::Args)]
pub struct EvalTracksArgs {
    /// The TUM RGB-D folder the tracks were computed on (depth maps and groundtruth.txt).
    #[arg(long)]
    dataset: PathBuf,
    /// The output folder of `track` (queries.npy, tracks.npy, visible.npy).
    #[arg(long)]
    tracks: PathBuf,
    /// Ground truth is visible where the frame's depth is within this fraction of the point's.
    #[arg(long, default_value_t = 0.03)]
    depth_tolerance: f64,
    /// Score in the video's own pixels instead of TAP-Vid's 256x256 frame
    /// (the thresholds 1-16 px are then pixels of the video).
    #[arg(long)]
    native_pixels: bool,
    /// Which frames are scored: every frame but the query's (strided), or
    /// only those after it (first, TAP-Vid's query-first protocol).
    #[arg(long, value_enum, default_value_t = QueryMode::Strided)]
    query_mode: QueryMode,
}

/// Runs the command.
pub fn run(a: EvalTracksArgs) -> anyhow::Result<()> {
    let options = TrackScoreOptions {
        depth_tolerance: a.depth_tolerance,
        native_pixels: a.native_pixels,
        mode: a.query_mode,
    };
    say!("{}", score_tracks(&a.dataset, &a.tracks, &options)?.table);
    Ok(())
}
