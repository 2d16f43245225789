//! `splatting-tapir eval-tracks`: tracks scored against the ground truth of
//! a TUM RGB-D folder with exact depth and poses (the `synth` scenes) with
//! TAP-Vid's metrics; a table and a JSON report beside the tracks.

use std::path::PathBuf;

use anyhow::{bail, Context};

use splatting_tapir::datasets::TumDataset;
use splatting_tapir::eval::tracks::{
    ground_truth, tapvid_metrics, to_tapvid_frame, QueryMode, THRESHOLDS,
};
use splatting_tapir::fileio::write_atomically;
use splatting_tapir::npy;
use splatting_tapir::track::read_queries;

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
    #[arg(long, value_enum, default_value_t = ModeArg::Strided)]
    query_mode: ModeArg,
}

/// tapnet's query modes, as the command line names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Every frame but the query's own.
    Strided,
    /// Only the frames after the query's.
    First,
}

/// Runs the command.
pub fn run(a: EvalTracksArgs) -> anyhow::Result<()> {
    let data = TumDataset::open(&a.dataset)?;
    let queries = read_queries(&a.tracks.join("queries.npy"))?;
    let read = |name: &str| -> anyhow::Result<(Vec<usize>, Vec<u8>)> {
        let p = a.tracks.join(name);
        Ok((
            Vec::new(),
            std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?,
        ))
    };
    let (_, tr) = read("tracks.npy")?;
    let (_, vis) = read("visible.npy")?;
    let (shape, pos) = npy::decode_f32(&tr).map_err(|e| anyhow::anyhow!("tracks.npy: {e}"))?;
    let (vshape, visible) =
        npy::decode_bool(&vis).map_err(|e| anyhow::anyhow!("visible.npy: {e}"))?;
    let [n, t, 2] = shape[..] else {
        bail!("tracks.npy has shape {shape:?}, expected [N, T, 2]");
    };
    if vshape != [n, t] || n != queries.len() {
        bail!(
            "visible.npy {vshape:?} and queries.npy ({} rows) do not match tracks.npy {shape:?}",
            queries.len()
        );
    }
    if t > data.frames.len() {
        bail!(
            "{t} tracked frames but the dataset has {}",
            data.frames.len()
        );
    }
    let mut depths = Vec::with_capacity(t);
    let mut poses = Vec::with_capacity(t);
    for i in 0..t {
        depths.push(
            data.read_depth(i)?
                .with_context(|| format!("frame {i} has no depth map"))?,
        );
        poses.push(
            data.frames[i]
                .pose
                .with_context(|| format!("frame {i} has no ground-truth pose"))?,
        );
    }
    let mut truth = ground_truth(&queries, &depths, &poses, &data.camera, a.depth_tolerance);
    let mut predicted: Vec<[f64; 2]> = pos.chunks(2).map(|c| [c[0] as f64, c[1] as f64]).collect();
    let (w, h) = (data.camera.width as usize, data.camera.height as usize);
    if !a.native_pixels {
        predicted = to_tapvid_frame(&predicted, w, h);
        truth.positions = to_tapvid_frame(&truth.positions, w, h);
    }
    let mode = match a.query_mode {
        ModeArg::Strided => QueryMode::Strided,
        ModeArg::First => QueryMode::First,
    };
    let m = tapvid_metrics(&predicted, &visible, &truth, &queries, t, mode);
    let mode_name = format!("{:?}", a.query_mode).to_lowercase();
    let unit = if a.native_pixels {
        format!("pixels of the {w}x{h} video")
    } else {
        "pixels of TAP-Vid's 256x256 frame".to_string()
    };
    // The file first: a closed stdout (`| head -1`) ends only the printing.
    let json = serde_json::json!({
        "dataset": a.dataset, "tracks": a.tracks, "points": n, "frames": t, "pairs": m.pairs,
        "visible_pairs": m.visible_pairs, "occlusion_accuracy": m.occlusion_accuracy,
        "thresholds_px": THRESHOLDS, "threshold_pixels": unit, "query_mode": mode_name, "position_accuracy": m.position_accuracy, "jaccard": m.jaccard,
        "average_position_accuracy": m.average_position_accuracy, "average_jaccard": m.average_jaccard,
    });
    let out = a.tracks.join("tapvid.json");
    write_atomically(&out, serde_json::to_string_pretty(&json)?.as_bytes())?;
    say!(
        "{n} tracks over {t} frames: {} pairs scored ({} visible in the ground truth), query mode {}; thresholds in {unit}\n",
        m.pairs,
        m.visible_pairs,
        mode_name
    );
    say!("{:<28} {:>8}", "metric", "value");
    say!("{:<28} {:>8.4}", "occlusion accuracy", m.occlusion_accuracy);
    for (k, thr) in THRESHOLDS.iter().enumerate() {
        say!(
            "{:<28} {:>8.4}",
            format!("position accuracy < {thr} px"),
            m.position_accuracy[k]
        );
    }
    say!(
        "{:<28} {:>8.4}",
        "average position accuracy",
        m.average_position_accuracy
    );
    say!("{:<28} {:>8.4}", "average Jaccard", m.average_jaccard);
    say!("\nreport: {}", out.display());
    Ok(())
}
