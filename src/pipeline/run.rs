//! The method end to end (SplattingTAPIR's Algorithm 1) as a list of stage
//! calls: tracks ([`super::tracks`]), depth ([`super::depth`]), lifting and
//! SIM-Sync ([`super::poses`]), the exports ([`super::outputs`]), splats
//! ([`super::splats`]) and the fly-through. The tracks, depth and splat
//! stages cache their outputs under `<out>/stages/<stage>/` keyed by the
//! hash of their inputs and options, so a re-run reuses finished stages, a
//! changed option re-runs only the stages after it, and a killed run
//! resumes (splat training from its last checkpoint); lifting and SIM-Sync
//! take seconds and are recomputed.

use std::path::Path;
use std::time::Instant;

use super::depth::{default_choice, depth_stage, DepthChoice, DepthInputs};
use super::features::{bridge_gaps, sift_stage};
use super::input::{InputOptions, RunInput};
use super::outputs::{
    write_exports, write_flythrough, write_points, OutputLayout, FLYTHROUGH_FRAMES,
};
use super::poses::{chain_baseline, pose_stage, PoseOptions};
use super::report::{evaluate, RunReport};
use super::splats::{splat_stage, SplatInputs, SplatOptions};
use super::tracks::{track_stage, TrackStageOptions, TrackerChoice};
use super::{err, PipelineError};
use crate::fileio::{write_atomically, FileError, OutputFolder};
use crate::gpu::GpuContext;

/// Where the run stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum Until {
    /// After the tracks.
    Tracks,
    /// After the depth maps.
    Depth,
    /// After the poses and the point cloud.
    Poses,
    /// After the splats and the fly-through (everything).
    Splats,
}

/// What a run does.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOptions {
    /// How the input is read (frames, intrinsics, frame rate).
    pub input: InputOptions,
    /// The tracker, its query points and chunks.
    pub tracks: TrackStageOptions,
    /// The depth source (`None`: the sensor's where the input has one,
    /// else triangulated from the tracks; see [`default_choice`]).
    pub depth: Option<DepthChoice>,
    /// Lifting, SIM-Sync and bundle adjustment.
    pub poses: PoseOptions,
    /// Splat training.
    pub splats: SplatOptions,
    /// Last stage.
    pub until: Until,
    /// Render the fly-through (`flythrough.mp4`, needs ffmpeg) after the splats.
    pub video: bool,
    /// Write into a non-empty folder this command did not make.
    pub overwrite: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            input: InputOptions::default(),
            tracks: TrackStageOptions::default(),
            depth: None,
            poses: PoseOptions::default(),
            splats: SplatOptions::default(),
            until: Until::Splats,
            video: true,
            overwrite: false,
        }
    }
}

/// Runs the pipeline on `input` (see [`RunInput::open`]) into `out`; `log`
/// gets one line per stage. The outputs of an earlier run into `out` that
/// this one does not write (a longer run's frames, the splats of a run that
/// went further) are removed at the end; nothing else there is touched.
pub fn run(
    ctx: &GpuContext,
    input: &Path,
    out: &Path,
    options: &RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<RunReport, PipelineError> {
    let file = |x: FileError| err("output")(x.to_string());
    let mut folder =
        OutputFolder::open(out, Some(input), "run", options.overwrite).map_err(file)?;
    let report = run_in(ctx, input, &mut folder, options, log)?;
    let removed = folder.finish().map_err(file)?;
    if !removed.is_empty() {
        log(&format!(
            "removed {} output(s) of an earlier run that this one did not write ({}{})",
            removed.len(),
            removed[..removed.len().min(3)].join(", "),
            if removed.len() > 3 { ", ..." } else { "" }
        ));
    }
    Ok(report)
}

fn run_in(
    ctx: &GpuContext,
    input: &Path,
    folder: &mut OutputFolder,
    options: &RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<RunReport, PipelineError> {
    let out = folder.path().to_path_buf();
    let mut report = RunReport::default();
    let t0 = Instant::now();
    let mut inp = RunInput::open(input, &options.input, &OutputLayout::stage(&out, "frames"))?;
    let camera = inp.camera;
    let t = inp.len();
    report.frames = t;
    report.camera = Some(camera);
    // The tracker's weights and the depth source are settled before any
    // work, so a missing one fails fast.
    options.tracks.tracker.check()?;
    let depth_choice = match &options.depth {
        Some(d) => Some(d.clone()),
        // A run that stops after the tracks needs no depth.
        None if options.until == Until::Tracks => {
            inp.has_sensor_depth().then_some(DepthChoice::Sensor)
        }
        None => Some(default_choice(&inp, None)),
    };
    if let Some(d) = &depth_choice {
        d.check()?;
    }
    let depth_name = depth_choice
        .as_ref()
        .map_or("none (stopping after the tracks)".into(), DepthChoice::name);
    report.sources = vec![
        (
            "input",
            format!("{} {}", inp.kind.name(), inp.root.display()),
        ),
        ("tracker", options.tracks.tracker.name()),
        ("depth", depth_name.clone()),
        ("intrinsics", inp.intrinsics_from.to_string()),
    ];
    let d = camera.distortion;
    log(&format!(
        "{t} frames of {}x{} from the {} {}\n  tracker: {}\n  depth: {}\n  intrinsics: {} \
         (fx {:.2}, fy {:.2}, cx {:.2}, cy {:.2}{})",
        camera.width,
        camera.height,
        inp.kind.name(),
        inp.root.display(),
        options.tracks.tracker.name(),
        depth_name,
        inp.intrinsics_from,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        if d.is_none() {
            String::new()
        } else {
            format!(
                "; k1 {}, k2 {}, p1 {}, p2 {}, k3 {}",
                d.k1, d.k2, d.p1, d.p2, d.k3
            )
        }
    ));
    for w in camera.warnings() {
        log(&format!("warning: {w}"));
    }

    // Stage 1: tracks.
    let started = Instant::now();
    let tracks_dir = OutputLayout::stage(&out, "tracks");
    let mut tracked = if options.tracks.tracker == TrackerChoice::Sift {
        sift_stage(&inp, &options.tracks, &tracks_dir, log)?
    } else {
        track_stage(ctx, &inp, &options.tracks, &tracks_dir, log)?
    };
    if options.tracks.tracker != TrackerChoice::Sift && options.tracks.bridge_gaps {
        report.bridges = bridge_gaps(&inp, &mut tracked.visible, &options.tracks, log)?
            .into_iter()
            .map(|b| {
                (
                    inp.stems[b.frame].clone(),
                    inp.stems[b.frame + 1].clone(),
                    b.shared,
                    b.tracks,
                )
            })
            .collect();
    }
    let visible = &tracked.visible;
    report.tracks = (visible.tracks, tracked.chunks.len(), tracked.linked);
    report.reused.push(("tracks", tracked.reused));
    report
        .seconds
        .push(("tracks", started.elapsed().as_secs_f64()));
    log(&format!(
        "tracks: {} tracks in {} chunk(s), {} visible observations",
        visible.tracks,
        tracked.chunks.len(),
        visible.len()
    ));
    if options.until == Until::Tracks {
        return finish(folder, report, t0);
    }

    // Stage 2: depth (settled above for every run past the tracks).
    let depth_choice = depth_choice.ok_or_else(|| err("depth")("no depth source".into()))?;
    let started = Instant::now();
    let depth = depth_stage(
        ctx,
        &DepthInputs {
            input: &inp,
            tracks: visible,
        },
        &depth_choice,
        &OutputLayout::stage(&out, "depth"),
        log,
    )?;
    report.reused.push(("depth", depth.reused));
    report.depth = depth.report.clone();
    if let Some(refined) = depth.camera {
        // The guessed intrinsics, refined where the depth was made: the
        // depth is in this camera, so lifting, the exports and the splats
        // must be too.
        inp.camera = refined;
        report.camera = Some(refined);
        if let Some(s) = report.sources.iter_mut().find(|s| s.0 == "intrinsics") {
            s.1 = format!("guessed, focal length refined to {:.1} px", refined.fx);
        }
    }
    // From here on, the camera is the one the depth is in.
    let camera = inp.camera;
    report
        .seconds
        .push(("depth", started.elapsed().as_secs_f64()));
    if options.until == Until::Depth {
        return finish(folder, report, t0);
    }

    // Stage 3: lifting, SIM-Sync and bundle adjustment, then the exports.
    let started = Instant::now();
    let mut pose_options = options.poses.clone();
    if options.tracks.tracker == TrackerChoice::Sift {
        // Lifting's two-view check fits consecutive video frames; photos
        // in file order need not see each other, and every SIFT match was
        // verified by its pair's epipolar geometry already.
        pose_options.lift.two_view = None;
    }
    let poses = pose_stage(
        visible,
        &depth,
        &depth_choice,
        &camera,
        &inp.timestamps,
        &|i| inp.frame(i),
        &pose_options,
        log,
    )?;
    report.lift = poses.lift;
    report.refine = poses.refine;
    report.links = poses.links;
    // The tracks with the loop links: the exports carry them too.
    let visible = &poses.visible;
    let rec = &poses.rec;
    report.unposed = (0..t)
        .filter(|f| !rec.frames.contains(f))
        .map(|f| inp.stems[f].clone())
        .collect();
    if !report.unposed.is_empty() {
        log(&format!(
            "poses: {} frame(s) share too few tracks with the rest and are not posed: {}",
            report.unposed.len(),
            report.unposed.join(", ")
        ));
    }
    report.gnc = rec
        .report
        .gnc
        .map(|g| (g.noise_bound, g.estimated, g.inliers, g.correspondences));
    let cert = &rec.report.certificate;
    report.certificate = Some((
        cert.lambda_min,
        cert.dual_value - cert.objective,
        cert.certified,
    ));
    report.posed = rec.frames.len();
    let file = |stage: &'static str| move |x: FileError| err(stage)(x.to_string());
    write_atomically(
        &folder
            .claim(OutputLayout::TRAJECTORY)
            .map_err(file("poses"))?,
        poses.estimate.to_tum().as_bytes(),
    )
    .map_err(file("poses"))?;
    let tracks: Vec<u32> = rec.points.iter().map(|p| p.track).collect();
    let cloud = write_points(folder, &inp, visible, &tracks, &poses.fused)?;
    write_exports(
        folder,
        &inp,
        &rec.frames,
        &poses.estimate,
        &cloud,
        visible,
        &tracks,
    )?;
    report
        .seconds
        .push(("poses", started.elapsed().as_secs_f64()));
    if let Some(gt) = &inp.groundtruth {
        let plot = folder
            .claim(OutputLayout::EVAL_PLOT)
            .map_err(file("evaluation"))?;
        report.errors = evaluate(gt, &poses.estimate, Some(&plot))?;
        if poses.refine.is_some() {
            report.simsync = evaluate(gt, &poses.simsync, None)?;
        }
        if let Some(chain) = chain_baseline(&poses, &options.poses, &inp.timestamps) {
            report.chain = evaluate(gt, &chain, None)?;
        }
    }
    log(&format!(
        "poses: {} of {t} frames, certificate λ_min {:.2e} ({}), GNC noise bound {}{}",
        report.posed,
        cert.lambda_min,
        if cert.certified {
            "certified"
        } else {
            "not certified"
        },
        match report.gnc {
            Some((bound, true, inliers, all)) => format!(
                "{bound:.4} (estimated from the residuals, at most {:.4}; {inliers} of {all} \
                 correspondences kept)",
                poses.noise_bound
            ),
            Some((bound, false, inliers, all)) => {
                format!("{bound:.4} ({inliers} of {all} correspondences kept)")
            }
            None => format!("{:.4}", poses.noise_bound),
        },
        report
            .errors
            .map(|e| format!(
                ", ATE {:.4} m ({:.3} % of the {:.2} m path)",
                e.ate,
                100.0 * e.ate / e.path,
                e.path
            ))
            .unwrap_or_default()
    ));
    if options.until == Until::Poses {
        return finish(folder, report, t0);
    }

    // Stage 4: splats from the estimated poses and the depth points.
    let started = Instant::now();
    let splats = splat_stage(
        ctx,
        &SplatInputs {
            input: &inp,
            depth: &depth,
            source: &depth_choice,
            poses: &poses,
        },
        &options.splats,
        folder,
        log,
    )?;
    report.reused.push(("splats", splats.reused));
    report.splats = splats.count;
    report.splat_quality = splats.quality;
    report
        .seconds
        .push(("splats", started.elapsed().as_secs_f64()));
    log(&format!(
        "splats: {} after {} steps{}",
        splats.count,
        options.splats.iterations,
        splats
            .quality
            .map(|(p, s)| format!(", held-out PSNR {p:.2} dB, SSIM {s:.4}"))
            .unwrap_or_default()
    ));

    // Stage 5: the fly-through. Without ffmpeg the run still succeeds: the
    // video is the one output that needs a tool outside the project.
    if options.video {
        let started = Instant::now();
        let written = write_flythrough(
            ctx,
            folder,
            &camera,
            &poses.estimate,
            &splats.splats,
            splats.fingerprint,
            &mut super::tenths("fly-through", "frames", FLYTHROUGH_FRAMES, &mut *log),
        );
        match written {
            Ok(reused) => {
                if reused {
                    log("fly-through: reusing flythrough.mp4 (same splats, camera and poses)");
                }
                report.reused.push(("flythrough", reused));
                report
                    .seconds
                    .push(("flythrough", started.elapsed().as_secs_f64()))
            }
            Err(e) => log(&format!("no fly-through: {e}")),
        }
    }
    finish(folder, report, t0)
}

/// Writes `report.json` (the run's total time and the files it wrote included).
fn finish(
    folder: &mut OutputFolder,
    mut report: RunReport,
    t0: Instant,
) -> Result<RunReport, PipelineError> {
    let fail = |x: FileError| err("report")(x.to_string());
    let path = folder.claim(OutputLayout::REPORT).map_err(fail)?;
    report.seconds.push(("total", t0.elapsed().as_secs_f64()));
    report.outputs = folder.claimed();
    write_atomically(
        &path,
        serde_json::to_string_pretty(&report.to_json())
            .unwrap_or_default()
            .as_bytes(),
    )
    .map_err(fail)?;
    Ok(report)
}
