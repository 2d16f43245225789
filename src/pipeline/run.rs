//! The method end to end (SplattingTAPIR's Algorithm 1): tracks
//! ([`super::tracks`]), depth ([`super::depth`]), lifting with cleaning,
//! SIM-Sync poses, then splats. The tracks, depth and splat stages cache
//! their outputs under `<out>/stages/<stage>/` keyed by the hash of their
//! inputs and options, so a re-run reuses finished stages and a changed
//! option re-runs only the stages after it; lifting and SIM-Sync take
//! seconds and are recomputed.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use glam::DVec3;

use super::depth::{default_choice, depth_stage, DepthChoice};
use super::input::{InputOptions, RunInput};
use super::tracks::{track_stage, TrackStageOptions};
use super::StageCache;
use crate::eval::{absolute_error, relative_error, Alignment};
use crate::export::ply::ColoredPoint;
use crate::export::{ColmapImage, ColmapModel, ColmapPoint, NerfstudioFrame, NerfstudioTransforms};
use crate::fileio::{write_atomically, write_png, FileError};
use crate::geometry::{Camera, Trajectory};
use crate::gpu::GpuContext;
use crate::lift::{lift_each, LiftOptions, LiftStats};
use crate::pose::refine::{bundle_adjust, RefineOptions, RefineReport};
use crate::pose::simsync::{
    synchronize, DisconnectedPolicy, FrameObservations, GncOptions, GraphConfig, Reconstruction,
    SimSyncConfig,
};
use crate::seeded::fnv1a_bytes;
use crate::splat::loss::Target;
use crate::splat::metrics::{psnr, ssim, to_unit};
use crate::splat::scene::{depth_points, make_view, Scene};
use crate::splat::train::{view_for_step, DepthWeight, TrainConfig, Trainer};
use crate::splat::{ply, HostSplats};

/// A stage failed; the message names the stage and what to do.
#[derive(Debug, thiserror::Error)]
#[error("{stage}: {msg}")]
pub struct PipelineError {
    /// The stage.
    pub stage: &'static str,
    /// What went wrong.
    pub msg: String,
}

fn err(stage: &'static str) -> impl Fn(String) -> PipelineError {
    move |msg| PipelineError { stage, msg }
}

/// Where the run stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Until {
    /// After the tracks.
    Tracks,
    /// After the depth maps.
    Depth,
    /// After the poses and the point cloud.
    Poses,
    /// After the splats (everything).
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
    /// else an error that says what to give).
    pub depth: Option<DepthChoice>,
    /// Lifting and cleaning; its maximum depth is the depth source's default
    /// unless [`RunOptions::max_depth`] is set.
    pub lift: LiftOptions,
    /// Lifting's maximum depth, overriding the depth source's default.
    pub max_depth: Option<f64>,
    /// Bundle adjustment of SIM-Sync's poses on the tracks' reprojection
    /// error (`None`: on unless the depth is a sensor's).
    pub refine: Option<bool>,
    /// Last stage.
    pub until: Until,
    /// Splat training steps.
    pub splat_iterations: usize,
    /// Hold out every K-th frame from splat training (0: none).
    pub eval_every: usize,
    /// Highest SH degree of the splats.
    pub sh_degree: usize,
    /// Initial weight of the splat trainer's depth term on each frame's
    /// depth map (brought to the world's scale by its Sim(3)); 0: off.
    pub depth_loss: f32,
    /// SIM-Sync's view graph: partners per frame (`None`: every pair that
    /// shares enough tracks).
    pub neighbours: Option<usize>,
    /// GNC's noise bound: the largest residual of an inlier, in the depth's
    /// units, fixed. `None`: estimated from the run's own residuals
    /// ([`GncOptions::estimate_noise`]), at most 1 cm for sensor depth and 3 %
    /// of the median lifted depth for a model's or a folder's.
    pub noise_bound: Option<f64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            input: InputOptions::default(),
            tracks: TrackStageOptions::default(),
            depth: None,
            lift: LiftOptions::default(),
            max_depth: None,
            refine: None,
            until: Until::Splats,
            splat_iterations: 7000,
            eval_every: 8,
            sh_degree: 3,
            depth_loss: 1.0,
            neighbours: Some(16),
            noise_bound: None,
        }
    }
}

/// Trajectory errors against the ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseErrors {
    /// ATE RMSE (Sim(3)-aligned), in metres of the ground truth.
    pub ate: f64,
    /// The ground-truth path length.
    pub path: f64,
    /// RPE over 10 frames: rotation RMSE in degrees and translation RMSE
    /// (`None` with 10 frames or fewer).
    pub rpe10: Option<(f64, f64)>,
}

/// What a run reports (`report.json`).
#[derive(Clone, Debug, Default)]
pub struct RunReport {
    /// Frames.
    pub frames: usize,
    /// The input in words, the tracker, the depth source, and where the
    /// intrinsics came from.
    pub sources: Vec<(&'static str, String)>,
    /// The camera used.
    pub camera: Option<Camera>,
    /// Seconds per stage, in order.
    pub seconds: Vec<(&'static str, f64)>,
    /// Whether each stage was reused from the cache.
    pub reused: Vec<(&'static str, bool)>,
    /// Tracks in all, chunks, and tracks linked across chunk boundaries.
    pub tracks: (usize, usize, usize),
    /// Lifting's filter counts.
    pub lift: LiftStats,
    /// SIM-Sync's certificate: smallest eigenvalue, duality gap, certified.
    pub certificate: Option<(f64, f64, bool)>,
    /// GNC in the global solve (the chain baseline estimates its own): the
    /// noise bound used, whether it was estimated, inlier and all
    /// correspondences.
    pub gnc: Option<(f64, bool, usize, usize)>,
    /// Frames posed.
    pub posed: usize,
    /// The global solve's errors, when the input has ground truth.
    pub errors: Option<PoseErrors>,
    /// Bundle adjustment's reprojection RMS before and after, when it ran.
    pub refine: Option<RefineReport>,
    /// SIM-Sync's own errors before bundle adjustment, when it ran.
    pub simsync: Option<PoseErrors>,
    /// The baseline the global solve should beat: robust pairwise
    /// alignments of consecutive frames, chained.
    pub chain: Option<PoseErrors>,
    /// Held-out PSNR and SSIM of the splats.
    pub splat_quality: Option<(f64, f64)>,
    /// Splats.
    pub splats: usize,
}

impl RunReport {
    /// The report as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let l = &self.lift;
        let errors = |e: &Option<PoseErrors>| {
            e.map(|e| {
                json!({
                    "ate_rmse_m": e.ate, "path_length_m": e.path,
                    "ate_percent_of_path": 100.0 * e.ate / e.path.max(1e-12),
                    "rpe10_rotation_deg": e.rpe10.map(|r| r.0),
                    "rpe10_translation_m": e.rpe10.map(|r| r.1),
                })
            })
        };
        let map = |v: Vec<(&'static str, serde_json::Value)>| {
            v.into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect::<serde_json::Map<_, _>>()
        };
        json!({
            "frames": self.frames,
            "sources": map(self.sources.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "camera": self.camera.map(|c| json!({
                "width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                "k1_k2_p1_p2_k3": [c.distortion.k1, c.distortion.k2, c.distortion.p1, c.distortion.p2, c.distortion.k3],
            })),
            "seconds": map(self.seconds.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "reused": map(self.reused.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "tracks": {"tracks": self.tracks.0, "chunks": self.tracks.1, "linked_across_chunks": self.tracks.2},
            "lift": {"observations": l.observations, "no_depth": l.no_depth, "too_far": l.too_far,
                     "discontinuity": l.discontinuity, "two_view": l.two_view, "kept": l.kept},
            "certificate": self.certificate.map(|(lm, gap, c)| json!({"lambda_min": lm, "gap": gap, "certified": c})),
            "gnc": self.gnc.map(|(bound, estimated, inliers, all)| json!({"noise_bound": bound,
                "estimated": estimated, "inliers": inliers, "correspondences": all})),
            "posed_frames": self.posed,
            "poses": errors(&self.errors),
            "chain_baseline": errors(&self.chain),
            "simsync_before_refinement": errors(&self.simsync),
            "refinement": self.refine.map(|r| json!({"rms_px_before": r.rms_px.0, "rms_px_after": r.rms_px.1,
                "iterations": r.iterations, "observations": r.observations.0, "inliers": r.observations.1})),
            "ate_percent_of_path": self.errors.map(|e| 100.0 * e.ate / e.path.max(1e-12)),
            "held_out_psnr": self.splat_quality.map(|q| q.0), "held_out_ssim": self.splat_quality.map(|q| q.1),
            "splats": self.splats,
        })
    }
}

/// Runs the pipeline on `input` (see [`RunInput::open`]) into `out`; `log`
/// gets one line per stage.
pub fn run(
    ctx: &GpuContext,
    input: &Path,
    out: &Path,
    options: &RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<RunReport, PipelineError> {
    let folder = crate::fileio::prepare_output_folder(out, Some(input))
        .map_err(|e| err("output")(e.to_string()))?;
    let report = run_in(ctx, input, out, options, log)?;
    folder.keep();
    Ok(report)
}

fn run_in(
    ctx: &GpuContext,
    input: &Path,
    out: &Path,
    options: &RunOptions,
    log: &mut dyn FnMut(&str),
) -> Result<RunReport, PipelineError> {
    let mut report = RunReport::default();
    let t0 = Instant::now();
    let inp = RunInput::open(input, &options.input, &out.join("stages/frames"))?;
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
        None if options.until == Until::Tracks => default_choice(&inp, None),
        None => Some(default_choice(&inp, None).ok_or_else(|| {
            err("depth")(format!(
                "{} ({}) has no depth sensor: give --depth model --depth-weights <Depth-Anything \
                 checkpoint> (weights/README.md) or --depth <folder of maps>",
                inp.root.display(),
                inp.kind.name()
            ))
        })?),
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
    log(&format!(
        "{t} frames of {}x{} from the {} {}\n  tracker: {}\n  depth: {}\n  intrinsics: {} \
         (fx {:.2}, fy {:.2}, cx {:.2}, cy {:.2})",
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
        camera.cy
    ));
    // Stage 1: tracks.
    let started = Instant::now();
    let tracked = track_stage(ctx, &inp, &options.tracks, &out.join("stages/tracks"), log)?;
    let visible = tracked.visible;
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
        return finish(out, report);
    }
    // Stage 2: depth.
    // Settled above for every run past the tracks.
    let depth_choice = depth_choice.ok_or_else(|| err("depth")("no depth source".into()))?;
    let started = Instant::now();
    let depth = depth_stage(ctx, &inp, &depth_choice, &out.join("stages/depth"), log)?;
    report.reused.push(("depth", depth.reused));
    report
        .seconds
        .push(("depth", started.elapsed().as_secs_f64()));
    if options.until == Until::Depth {
        return finish(out, report);
    }
    // Stage 3: lifting and cleaning.
    let started = Instant::now();
    let lift_options = LiftOptions {
        max_depth: options.max_depth.unwrap_or(depth.max_depth),
        ..options.lift
    };
    let (observations, stats) = lift_each(
        &visible,
        |f| depth.map(f).map(|m| Some(Cow::Owned(m))),
        &camera,
        &lift_options,
    )?;
    report.lift = stats;
    log(&format!(
        "lifting: {} observations, {} without depth, {} deeper than {:.1}, {} on discontinuities, \
         {} failed the two-view check, {} kept",
        stats.observations,
        stats.no_depth,
        stats.too_far,
        lift_options.max_depth,
        stats.discontinuity,
        stats.two_view,
        stats.kept
    ));
    if stats.kept == 0 {
        return Err(err("lifting")(format!(
            "none of the {} observations was kept ({} without depth, {} too far, {} on \
             discontinuities, {} failed the two-view check): check the depth maps (holes or \
             zeros everywhere?) and --max-depth",
            stats.observations, stats.no_depth, stats.too_far, stats.discontinuity, stats.two_view
        )));
    }
    report
        .seconds
        .push(("lift", started.elapsed().as_secs_f64()));
    // Stage 4: SIM-Sync over every frame, GNC rejecting what cleaning left.
    let started = Instant::now();
    let noise_bound = options.noise_bound.unwrap_or_else(|| match depth_choice {
        DepthChoice::Sensor => 0.01,
        _ => 0.03 * median_depth(&observations),
    });
    let gnc = GncOptions {
        estimate_noise: options.noise_bound.is_none(),
        ..GncOptions::new(noise_bound)
    };
    let config = |window: Option<usize>, neighbours: Option<usize>| SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: 12,
            temporal_window: window,
            max_neighbours: neighbours,
            // Track noise moves a lifted point in proportion to its depth;
            // weighting by that variance took orbit's 10-frame rotation
            // error from 0.053° to 0.035° (BENCHMARKS.md).
            depth_weighted: true,
        },
        gnc: Some(gnc),
        // Frames that share too few tracks with the rest are left unposed
        // (and named) rather than failing the run.
        disconnected: DisconnectedPolicy::PerComponent,
        ..SimSyncConfig::default()
    };
    let largest = |recs: Vec<Reconstruction>| recs.into_iter().max_by_key(|r| r.frames.len());
    let rec = synchronize(&observations, &config(None, options.neighbours))
        .ok()
        .and_then(largest)
        .filter(|r| r.frames.len() >= 2)
        .ok_or_else(|| {
            err("poses")(format!(
                "no two frames share {} lifted tracks: more --points, less motion per frame, or \
                 check the depth (lifting kept {} of {} observations)",
                12, stats.kept, stats.observations
            ))
        })?;
    if rec.frames.len() < t {
        let unposed: Vec<&str> = (0..t)
            .filter(|f| !rec.frames.contains(f))
            .map(|f| inp.stems[f].as_str())
            .collect();
        log(&format!(
            "poses: {} frame(s) share too few tracks with the rest and are not posed: {}",
            unposed.len(),
            unposed.join(", ")
        ));
    }
    let rec = &rec;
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
    let trajectory = |r: &crate::pose::simsync::Reconstruction| {
        let mut tr = Trajectory::default();
        for (k, &f) in r.frames.iter().enumerate() {
            tr.timestamps.push(inp.timestamps[f]);
            tr.poses.push(r.poses[k].pose());
        }
        tr
    };
    let mut estimate = trajectory(rec);
    let mut fused: Vec<DVec3> = rec.points.iter().map(|p| p.position).collect();
    let simsync_estimate = estimate.clone();
    let refine = options
        .refine
        .unwrap_or(!matches!(depth_choice, DepthChoice::Sensor));
    if refine {
        let points: Vec<(u32, DVec3)> = rec.points.iter().map(|p| (p.track, p.position)).collect();
        let (poses, xs, r) = bundle_adjust(
            &observations,
            &rec.frames,
            &estimate.poses,
            &points,
            &RefineOptions {
                focal_px: camera.fx,
                ..RefineOptions::default()
            },
        );
        estimate.poses = poses;
        fused = xs;
        report.refine = Some(r);
        log(&format!(
            "bundle adjustment: reprojection RMS {:.3} px over {} observations -> {:.3} px over the {} \
             inliers, {} iterations",
            r.rms_px.0, r.observations.0, r.rms_px.1, r.observations.1, r.iterations
        ));
    }
    write_atomically(&out.join("trajectory.txt"), estimate.to_tum().as_bytes())
        .map_err(|x| err("poses")(x.to_string()))?;
    // The coloured cloud: each fused track's colour where it was first seen,
    // reading each of those frames once.
    let mut first_seen: HashMap<u32, (usize, u32, u32)> = HashMap::new();
    for (f, obs) in visible.frames.iter().enumerate() {
        for o in obs {
            first_seen.entry(o.track).or_insert((
                f,
                (o.x as u32).min(camera.width - 1),
                (o.y as u32).min(camera.height - 1),
            ));
        }
    }
    let mut cloud: Vec<(DVec3, [u8; 3])> = fused.iter().map(|&p| (p, [128; 3])).collect();
    let mut by_frame: Vec<(usize, usize, u32, u32)> = rec
        .points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| first_seen.get(&p.track).map(|&(f, x, y)| (f, i, x, y)))
        .collect();
    by_frame.sort_unstable();
    for group in by_frame.chunk_by(|a, b| a.0 == b.0) {
        let frame = inp.frame(group[0].0)?;
        for &(_, i, x, y) in group {
            cloud[i].1 = frame.get_pixel(x, y).0;
        }
    }
    let points: Vec<ColoredPoint> = cloud
        .iter()
        .map(|(p, c)| ColoredPoint {
            position: p.as_vec3(),
            color: *c,
        })
        .collect();
    crate::export::ply::write(&out.join("points.ply"), &points)
        .map_err(|x| err("poses")(x.to_string()))?;
    write_exports(out, &inp, &camera, rec.frames.as_slice(), &estimate, &cloud)?;
    report
        .seconds
        .push(("poses", started.elapsed().as_secs_f64()));
    if let Some(gt) = &inp.groundtruth {
        report.errors = evaluate(gt, &estimate, Some(&out.join("trajectory.eval.png")))?;
        if refine {
            report.simsync = evaluate(gt, &simsync_estimate, None)?;
        }
        // The chain: only consecutive frames joined, each edge aligned on its
        // own (on a tree SIM-Sync's solution is the pairwise alignments).
        if let Some(chain) = synchronize(&observations, &config(Some(1), None))
            .ok()
            .and_then(largest)
        {
            report.chain = evaluate(gt, &trajectory(&chain), None)?;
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
                "{bound:.4} (estimated from the residuals, at most {noise_bound:.4}; {inliers} of \
                 {all} correspondences kept)"
            ),
            Some((bound, false, inliers, all)) => {
                format!("{bound:.4} ({inliers} of {all} correspondences kept)")
            }
            None => format!("{noise_bound:.4}"),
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
        return finish(out, report);
    }
    // Stage 5: splats from the estimated poses and the depth points.
    let started = Instant::now();
    let mut views = Vec::new();
    let mut seeds = Vec::new();
    for (k, &f) in rec.frames.iter().enumerate() {
        let pose = estimate.poses[k];
        // A frame's depth is in its own units: Sim(3)'s scale maps them to the world's.
        let mut map = depth.map(f)?;
        let scale = rec.poses[k].scale as f32;
        map.data.iter_mut().for_each(|z| *z *= scale);
        let frame = inp.frame(f)?;
        if f % 5 == 0 {
            seeds.extend(depth_points(&map, &frame, &camera, &pose, 4000));
        }
        let view = make_view(inp.stems[f].clone(), frame, &camera, &pose, 1);
        views.push(if options.depth_loss > 0.0 {
            view.with_depth(&map, &camera)
        } else {
            view
        });
    }
    let scene = Scene::new(views, seeds);
    let (train, test) = scene.split(options.eval_every);
    let config = TrainConfig {
        iterations: options.splat_iterations,
        sh_degree: options.sh_degree,
        depth_weight: DepthWeight::starting_at(options.depth_loss),
        ..TrainConfig::default()
    };
    let splat_dir = out.join("stages/splats");
    let scales: Vec<u8> = rec
        .poses
        .iter()
        .flat_map(|p| p.scale.to_le_bytes())
        .collect();
    let splat_key = serde_json::json!({
        "frames_fnv1a": inp.frames_hash, "poses_fnv1a": fnv1a_bytes(estimate.to_tum().as_bytes()),
        "scales_fnv1a": fnv1a_bytes(&scales), "depth": depth_choice.name(),
        "iterations": options.splat_iterations, "sh": options.sh_degree,
        "eval_every": options.eval_every, "depth_loss": options.depth_loss, "version": 3,
    });
    let mut cache = StageCache::open(&splat_dir, "splats", &splat_key)
        .map_err(|x| err("splats")(x.to_string()))?;
    let host = match cache
        .read("splats.ply")
        .and_then(|b| ply::decode_ply(&b, &splat_dir.join("splats.ply")).ok())
    {
        Some(h) => {
            report.reused.push(("splats", true));
            h
        }
        None => {
            let init = HostSplats::from_points(&scene.points, 0);
            let mut trainer = Trainer::new(ctx, &init, scene.extent, config)
                .map_err(|x| err("splats")(x.to_string()))?;
            let targets: Vec<Target> = train
                .iter()
                .map(|&i| {
                    let v = &scene.views[i];
                    Target::upload_with_depth(ctx, &v.image, v.depth.as_deref())
                })
                .collect::<Result<_, _>>()
                .map_err(|x| err("splats")(x.to_string()))?;
            while trainer.steps() < options.splat_iterations {
                let k = view_for_step(0, trainer.steps(), train.len());
                trainer
                    .step(ctx, &scene.views[train[k]].camera, &targets[k], false)
                    .map_err(|x| err("splats")(x.to_string()))?;
            }
            let h = trainer
                .splats()
                .download(ctx)
                .map_err(|x| err("splats")(x.to_string()))?;
            cache
                .write("splats.ply", &ply::encode_ply(&h))
                .map_err(|x| err("splats")(x.to_string()))?;
            report.reused.push(("splats", false));
            h
        }
    };
    report.splats = host.len();
    ply::write_ply(&out.join("splats.ply"), &host).map_err(|x| err("splats")(x.to_string()))?;
    let splats =
        crate::splat::Splats::upload(ctx, &host).map_err(|x| err("splats")(x.to_string()))?;
    let rast = crate::splat::Rasterizer::new(ctx, crate::splat::RenderOptions::default());
    let renders = out.join("renders/test");
    std::fs::create_dir_all(&renders).map_err(|x| err("splats")(x.to_string()))?;
    let (mut sum_p, mut sum_s) = (0.0, 0.0);
    for &i in &test {
        let v = &scene.views[i];
        let (rgb, img) = rast
            .render_image(ctx, &splats, &v.camera)
            .map_err(|x| err("splats")(x.to_string()))?;
        let truth = to_unit(&v.image);
        sum_p += psnr(&rgb, &truth);
        sum_s += ssim(&rgb, &truth, img.width() as usize, img.height() as usize);
        write_png(&renders.join(format!("{}.png", v.name)), &img)
            .map_err(|x| err("splats")(x.to_string()))?;
    }
    if !test.is_empty() {
        report.splat_quality = Some((sum_p / test.len() as f64, sum_s / test.len() as f64));
    }
    report
        .seconds
        .push(("splats", started.elapsed().as_secs_f64()));
    log(&format!(
        "splats: {} after {} steps{}",
        host.len(),
        options.splat_iterations,
        report
            .splat_quality
            .map(|(p, s)| format!(", held-out PSNR {p:.2} dB, SSIM {s:.4}"))
            .unwrap_or_default()
    ));
    report.seconds.push(("total", t0.elapsed().as_secs_f64()));
    finish(out, report)
}

/// ATE (Sim(3)-aligned) and RPE over 10 frames of `estimate` against
/// `gt`, with the evaluation figure written to `plot` when given; `None`
/// when fewer than 3 poses associate.
fn evaluate(
    gt: &Trajectory,
    estimate: &Trajectory,
    plot: Option<&Path>,
) -> Result<Option<PoseErrors>, PipelineError> {
    let e = err("evaluation");
    let (reference, est) = gt.associate(estimate, 0.02);
    if reference.len() < 3 {
        return Ok(None);
    }
    let ape = absolute_error(&reference, &est, Alignment::Sim3).map_err(|x| e(x.to_string()))?;
    let path = reference
        .poses
        .windows(2)
        .map(|w| (w[1].translation - w[0].translation).length())
        .sum();
    let aligned =
        crate::eval::align(&reference, &est, Alignment::Sim3).map_err(|x| e(x.to_string()))?;
    let rpe10 = if reference.len() > 10 {
        let rpe = relative_error(&reference, &aligned, 10).map_err(|x| e(x.to_string()))?;
        Some((rpe.rotation_stats.rmse, rpe.translation_stats.rmse))
    } else {
        None
    };
    if let Some(plot) = plot {
        crate::eval::plot::write_plot(
            plot,
            &reference,
            &aligned,
            &ape.translation,
            "estimate vs ground truth (Sim(3) aligned)",
        )
        .map_err(|x| e(x.to_string()))?;
    }
    Ok(Some(PoseErrors {
        ate: ape.translation_stats.rmse,
        path,
        rpe10,
    }))
}

/// The median depth of the lifted points: the scale a relative or learned
/// depth's noise bound is set against.
fn median_depth(frames: &[FrameObservations]) -> f64 {
    let mut z: Vec<f64> = frames
        .iter()
        .flat_map(|f| f.points.iter().map(|p| p.z))
        .collect();
    if z.is_empty() {
        return 1.0;
    }
    let k = z.len() / 2;
    *z.select_nth_unstable_by(k, f64::total_cmp).1
}

/// The COLMAP model (`sparse/0/`, `images/`) and `transforms.json` of the estimate.
fn write_exports(
    out: &Path,
    inp: &RunInput,
    camera: &Camera,
    frames: &[usize],
    estimate: &Trajectory,
    cloud: &[(DVec3, [u8; 3])],
) -> Result<(), PipelineError> {
    let fail = |x: FileError| err("export")(x.to_string());
    let images = out.join("images");
    std::fs::create_dir_all(&images).map_err(|e| fail(FileError::io(&images, e)))?;
    let mut model = ColmapModel {
        cameras: vec![(1, *camera)],
        ..Default::default()
    };
    let mut transforms = NerfstudioTransforms {
        camera: *camera,
        frames: Vec::new(),
        ply_file_path: Some("points.ply".into()),
    };
    for (k, &f) in frames.iter().enumerate() {
        let name = format!("{}.png", inp.stems[f]);
        write_png(&images.join(&name), &inp.frame(f)?).map_err(fail)?;
        model.images.push(ColmapImage {
            id: k as u32 + 1,
            camera_id: 1,
            name: name.clone(),
            pose: estimate.poses[k],
            points2d: Vec::new(),
        });
        transforms.frames.push(NerfstudioFrame {
            file_path: format!("images/{name}"),
            pose: estimate.poses[k],
        });
    }
    model.points = cloud
        .iter()
        .enumerate()
        .map(|(i, (p, c))| ColmapPoint {
            id: i as u64 + 1,
            position: *p,
            color: *c,
            error: 0.0,
            track: Vec::new(),
        })
        .collect();
    let sparse = out.join("sparse/0");
    std::fs::create_dir_all(&sparse).map_err(|e| fail(FileError::io(&sparse, e)))?;
    model.write(&sparse).map_err(fail)?;
    transforms.write(&out.join("transforms.json")).map_err(fail)
}

fn finish(out: &Path, report: RunReport) -> Result<RunReport, PipelineError> {
    write_atomically(
        &out.join("report.json"),
        serde_json::to_string_pretty(&report.to_json())
            .unwrap_or_default()
            .as_bytes(),
    )
    .map_err(|x| err("report")(x.to_string()))?;
    Ok(report)
}
