//! The scoring commands' stage: an estimated trajectory against ground
//! truth (`eval`: APE and RPE as evo computes them, a JSON report and a
//! figure) and tracks against a synthetic scene's exact depth and poses
//! (`eval-tracks`: TAP-Vid's metrics). Each writes its report before it
//! returns the table to print.

use std::path::{Path, PathBuf};

use super::PipelineError;
use crate::datasets::TumDataset;
use crate::eval::plot::write_plot;
use crate::eval::tracks::{ground_truth, tapvid_metrics, to_tapvid_frame, QueryMode, THRESHOLDS};
use crate::eval::{absolute_error, align, relative_error, Alignment, ErrorStats};
use crate::fileio::write_atomically;
use crate::geometry::Trajectory;
use crate::npy;
use crate::track::read_queries;

fn fail(stage: &'static str) -> impl Fn(String) -> PipelineError {
    move |msg| PipelineError { stage, msg }
}

/// How `eval` scores a trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryScoreOptions {
    /// Largest timestamp difference of associated poses, in seconds.
    pub max_diff: f64,
    /// The alignment before the errors.
    pub alignment: Alignment,
    /// RPE's frame distance.
    pub delta: usize,
    /// The JSON report (`None`: `<est>.eval.json`).
    pub json: Option<PathBuf>,
    /// The figure (`None`: `<est>.eval.png`).
    pub plot: Option<PathBuf>,
}

/// What was scored and where it went.
pub struct Scored {
    /// The table to print.
    pub table: String,
    /// The files written.
    pub files: Vec<PathBuf>,
}

fn stats_json(s: &ErrorStats) -> serde_json::Value {
    serde_json::json!({
        "rmse": s.rmse, "mean": s.mean, "median": s.median, "std": s.std,
        "min": s.min, "max": s.max, "sse": s.sse,
    })
}

/// `est` against `gt` (any trajectory format [`Trajectory::read_any`] reads).
pub fn score_trajectory(
    gt: &Path,
    est: &Path,
    options: &TrajectoryScoreOptions,
) -> Result<Scored, PipelineError> {
    let fail = fail("eval");
    let (max_diff, alignment) = (options.max_diff, options.alignment);
    let full_reference = Trajectory::read_any(gt).map_err(|e| fail(e.to_string()))?;
    let full_estimate = Trajectory::read_any(est).map_err(|e| fail(e.to_string()))?;
    for (path, t) in [(gt, &full_reference), (est, &full_estimate)] {
        if t.len() < 3 {
            return Err(fail(format!(
                "{}: {} poses; ATE and RPE need at least 3 (an alignment is defined by 3)",
                path.display(),
                t.len()
            )));
        }
    }
    let (reference, estimate) = full_reference.associate(&full_estimate, max_diff);
    if reference.len() < 3 {
        return Err(fail(format!(
            "only {} of {} ground-truth and {} estimated poses have timestamps within {max_diff} s \
             of each other; check the files or raise --max-diff",
            reference.len(),
            full_reference.len(),
            full_estimate.len()
        )));
    }
    let eval = |e: crate::eval::EvalError| fail(e.to_string());
    let ape = absolute_error(&reference, &estimate, alignment).map_err(eval)?;
    let aligned = align(&reference, &estimate, alignment).map_err(eval)?;
    let rpe = relative_error(&reference, &aligned, options.delta).map_err(eval)?;
    let report = serde_json::json!({
        "ground_truth": gt, "estimate": est, "poses": reference.len(),
        "alignment": format!("{alignment:?}"), "rpe_delta_frames": options.delta,
        "rpe_pairs": rpe.translation.len(), "max_diff_s": max_diff,
        "ground_truth_poses": full_reference.len(), "estimated_poses": full_estimate.len(),
        "ate_translation": stats_json(&ape.translation_stats),
        "ate_rotation_deg": stats_json(&ape.rotation_stats),
        "rpe_translation": stats_json(&rpe.translation_stats),
        "rpe_rotation_deg": stats_json(&rpe.rotation_stats),
        "ate_translation_per_pose": ape.translation,
    });
    let out = (options.json.clone()).unwrap_or_else(|| est.with_extension("eval.json"));
    let json = serde_json::to_string_pretty(&report).map_err(|e| fail(e.to_string()))?;
    write_atomically(&out, json.as_bytes()).map_err(|e| fail(e.to_string()))?;
    let figure = (options.plot.clone()).unwrap_or_else(|| est.with_extension("eval.png"));
    let name = |p: &Path| {
        p.file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned()
    };
    let title = format!(
        "{} vs {} ({alignment:?} alignment): ATE rmse {:.4} m",
        name(est),
        name(gt),
        ape.translation_stats.rmse
    );
    write_plot(&figure, &reference, &aligned, &ape.translation, &title)
        .map_err(|e| fail(e.to_string()))?;
    let mut table = vec![
        format!(
            "{} poses associated ({} in ground truth, {} estimated, max difference {max_diff} s), \
             alignment {alignment:?}\n",
            reference.len(),
            full_reference.len(),
            full_estimate.len()
        ),
        format!(
            "{:<24} {:>10} {:>10} {:>10} {:>10} {:>8}",
            "metric", "rmse", "mean", "median", "max", "over"
        ),
    ];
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
        table.push(format!(
            "{name:<24} {:>10.5} {:>10.5} {:>10.5} {:>10.5} {n:>3} {unit}",
            s.rmse, s.mean, s.median, s.max
        ));
    }
    table.push(format!("\nreport: {}", out.display()));
    table.push(format!("figure: {}", figure.display()));
    Ok(Scored {
        table: table.join("\n"),
        files: vec![out, figure],
    })
}

/// How `eval-tracks` scores tracks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackScoreOptions {
    /// A point is occluded where its depth is this much (relative) behind
    /// the depth map's.
    pub depth_tolerance: f64,
    /// Thresholds in the video's pixels instead of TAP-Vid's 256x256 frame.
    pub native_pixels: bool,
    /// TAP-Vid's query mode.
    pub mode: QueryMode,
}

/// The tracks in `tracks` (`queries.npy`, `tracks.npy`, `visible.npy`, as
/// `track` writes them) against the TUM RGB-D folder `dataset`'s exact
/// depth and poses; writes `tapvid.json` beside the tracks.
pub fn score_tracks(
    dataset: &Path,
    tracks: &Path,
    options: &TrackScoreOptions,
) -> Result<Scored, PipelineError> {
    let fail = fail("eval-tracks");
    let data = TumDataset::open(dataset).map_err(|e| fail(e.to_string()))?;
    let queries = read_queries(&tracks.join("queries.npy")).map_err(|e| fail(e.to_string()))?;
    let read = |name: &str| {
        let p = tracks.join(name);
        std::fs::read(&p).map_err(|e| fail(format!("reading {}: {e}", p.display())))
    };
    let (tr, vis) = (read("tracks.npy")?, read("visible.npy")?);
    let (shape, pos) = npy::decode_f32(&tr).map_err(|e| fail(format!("tracks.npy: {e}")))?;
    let (vshape, visible) =
        npy::decode_bool(&vis).map_err(|e| fail(format!("visible.npy: {e}")))?;
    let [n, t, 2] = shape[..] else {
        return Err(fail(format!(
            "tracks.npy has shape {shape:?}, expected [N, T, 2]"
        )));
    };
    if vshape != [n, t] || n != queries.len() {
        return Err(fail(format!(
            "visible.npy {vshape:?} and queries.npy ({} rows) do not match tracks.npy {shape:?}",
            queries.len()
        )));
    }
    if t > data.frames.len() {
        let frames = data.frames.len();
        return Err(fail(format!(
            "{t} tracked frames but the dataset has {frames}"
        )));
    }
    let mut depths = Vec::with_capacity(t);
    let mut poses = Vec::with_capacity(t);
    for i in 0..t {
        let depth = data.read_depth(i).map_err(|e| fail(e.to_string()))?;
        depths.push(depth.ok_or_else(|| fail(format!("frame {i} has no depth map")))?);
        let pose = data.frames[i].pose;
        poses.push(pose.ok_or_else(|| fail(format!("frame {i} has no ground-truth pose")))?);
    }
    let tolerance = options.depth_tolerance;
    let mut truth = ground_truth(&queries, &depths, &poses, &data.camera, tolerance);
    let mut predicted: Vec<[f64; 2]> = pos.chunks(2).map(|c| [c[0] as f64, c[1] as f64]).collect();
    let (w, h) = (data.camera.width as usize, data.camera.height as usize);
    if !options.native_pixels {
        predicted = to_tapvid_frame(&predicted, w, h);
        truth.positions = to_tapvid_frame(&truth.positions, w, h);
    }
    let m = tapvid_metrics(&predicted, &visible, &truth, &queries, t, options.mode);
    let mode_name = format!("{:?}", options.mode).to_lowercase();
    let unit = if options.native_pixels {
        format!("pixels of the {w}x{h} video")
    } else {
        "pixels of TAP-Vid's 256x256 frame".to_string()
    };
    let json = serde_json::json!({
        "dataset": dataset, "tracks": tracks, "points": n, "frames": t, "pairs": m.pairs,
        "visible_pairs": m.visible_pairs, "occlusion_accuracy": m.occlusion_accuracy,
        "thresholds_px": THRESHOLDS, "threshold_pixels": unit, "query_mode": mode_name,
        "position_accuracy": m.position_accuracy, "jaccard": m.jaccard,
        "average_position_accuracy": m.average_position_accuracy, "average_jaccard": m.average_jaccard,
    });
    let out = tracks.join("tapvid.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| fail(e.to_string()))?;
    write_atomically(&out, text.as_bytes()).map_err(|e| fail(e.to_string()))?;
    let row = |name: &str, v: f64| format!("{name:<28} {v:>8.4}");
    let mut table = vec![
        format!(
            "{n} tracks over {t} frames: {} pairs scored ({} visible in the ground truth), query \
             mode {mode_name}; thresholds in {unit}\n",
            m.pairs, m.visible_pairs
        ),
        format!("{:<28} {:>8}", "metric", "value"),
        row("occlusion accuracy", m.occlusion_accuracy),
    ];
    for (k, thr) in THRESHOLDS.iter().enumerate() {
        let name = format!("position accuracy < {thr} px");
        table.push(row(&name, m.position_accuracy[k]));
    }
    table.push(row(
        "average position accuracy",
        m.average_position_accuracy,
    ));
    table.push(row("average Jaccard", m.average_jaccard));
    table.push(format!("\nreport: {}", out.display()));
    Ok(Scored {
        table: table.join("\n"),
        files: vec![out],
    })
}
