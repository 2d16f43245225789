//! `demo`: the method end to end with nothing to download: a synthetic
//! textured room rendered first (40 frames of 160x120 with exact depth and
//! poses), run with its sensor depth through splats, then posed again with
//! its depth withheld (`--depth triangulate`), as footage with neither a
//! depth sensor nor Depth-Anything's weights is.

use std::path::{Path, PathBuf};

use super::depth::DepthChoice;
use super::report::RunReport;
use super::run::{run, RunOptions, Until};
use super::splats::SplatOptions;
use super::tracks::TrackStageOptions;
use super::PipelineError;
use crate::fileio::OutputFolder;
use crate::gpu::GpuContext;
use crate::synth::{write_sequence_in, SceneKind, SynthOptions};

/// The demo's two runs and where they are.
pub struct DemoReports {
    /// With the room's sensor depth, through splats.
    pub with_depth: (PathBuf, RunReport),
    /// Its depth withheld, through poses.
    pub without_depth: (PathBuf, RunReport),
}

/// The demo's synthetic input.
pub const DEMO_SCENE: SynthOptions = SynthOptions {
    scene: SceneKind::TexturedRoom,
    frames: 40,
    width: 160,
    height: 120,
    distortion: false,
    corrupt_depth: false,
};

fn fail(msg: impl ToString) -> PipelineError {
    PipelineError {
        stage: "demo",
        msg: msg.to_string(),
    }
}

/// Runs the demo into `out` (`input/`, `results/`, `results-without-depth/`).
pub fn demo(
    ctx: &GpuContext,
    out: &Path,
    overwrite: bool,
    log: &mut dyn FnMut(&str),
) -> Result<DemoReports, PipelineError> {
    // The demo's folder holds its own two: the rendered input and the results.
    let top = OutputFolder::open(out, None, "demo", overwrite).map_err(fail)?;
    let data = out.join("input");
    let synth = DEMO_SCENE;
    log(&format!(
        "rendering a synthetic room ({} frames, {}x{}) into {}",
        synth.frames,
        synth.width,
        synth.height,
        data.display()
    ));
    let mut input = OutputFolder::open(&data, None, "synth", overwrite).map_err(fail)?;
    write_sequence_in(&mut input, &synth)
        .map_err(|e| fail(format!("rendering the demo scene: {e}")))?;
    input.finish().map_err(fail)?;
    let options = RunOptions {
        tracks: TrackStageOptions {
            points: 600,
            ..TrackStageOptions::default()
        },
        // 600 steps: at 300 the splats scored 35.6 dB held out; the loss's
        // runs layout paid for 300 more at the demo's old wall time (38.0
        // dB, BENCHMARKS.md). Densification starts at step 500 and, scaled
        // to the run's length, stops at 300: the 16,960 initial splats are
        // refined, not multiplied.
        splats: SplatOptions {
            iterations: 600,
            sh_degree: 1,
            ..SplatOptions::default()
        },
        overwrite,
        ..RunOptions::default()
    };
    let results = out.join("results");
    let with_depth = run(ctx, &data, &results, &options, log)?;
    let without = out.join("results-without-depth");
    log("\nthe same frames, their depth withheld (--depth triangulate --until poses):");
    let bare = RunOptions {
        depth: Some(DepthChoice::Triangulate),
        until: Until::Poses,
        ..options
    };
    let without_depth = run(ctx, &data, &without, &bare, log)?;
    top.finish().map_err(fail)?;
    Ok(DemoReports {
        with_depth: (results, with_depth),
        without_depth: (without, without_depth),
    })
}
