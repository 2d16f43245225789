//! The method end to end (SplattingTAPIR's Algorithm 1): tracks, depth,
//! lifting with cleaning, SIM-Sync poses, then splats; every stage's output
//! cached under `<out>/stages/<stage>/` by the hash of its inputs and
//! options, so a re-run reuses finished stages and a changed option re-runs
//! only the stages after it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::DVec3;
use image::RgbImage;

use super::StageCache;
use crate::datasets::TumDataset;
use crate::eval::{absolute_error, relative_error, Alignment};
use crate::export::ply::ColoredPoint;
use crate::export::{ColmapImage, ColmapModel, ColmapPoint, NerfstudioFrame, NerfstudioTransforms};
use crate::fileio::{write_atomically, write_png, FileError};
use crate::geometry::{Camera, DepthMap, Pose, Trajectory};
use crate::gpu::GpuContext;
use crate::lift::{lift, LiftOptions, LiftStats};
use crate::pose::simsync::{synchronize, GncOptions, GraphConfig, SimSyncConfig};
use crate::seeded::fnv1a_bytes;
use crate::splat::loss::Target;
use crate::splat::metrics::{psnr, ssim, to_unit};
use crate::splat::scene::{depth_points, make_view, Scene};
use crate::splat::train::{view_for_step, TrainConfig, Trainer};
use crate::splat::{ply, HostSplats};
use crate::track::klt::{corner_queries, CornerOptions, Klt};
use crate::track::{files, Clip, Tracks, VisibleTracks};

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
    /// Tracked points in all (Shi-Tomasi corners spread over the query frames).
    pub points: usize,
    /// A query frame every this many frames (TAPIR-50's chunk is 50; KLT
    /// re-detects more often, as its tracks are shorter).
    pub query_every: usize,
    /// Lifting and cleaning.
    pub lift: LiftOptions,
    /// Last stage.
    pub until: Until,
    /// Splat training steps.
    pub splat_iterations: usize,
    /// Hold out every K-th frame from splat training (0: none).
    pub eval_every: usize,
    /// Highest SH degree of the splats.
    pub sh_degree: usize,
    /// Frames used at most (all when `None`).
    pub max_frames: Option<usize>,
    /// Render a fly-through video (needs ffmpeg).
    pub video: bool,
    /// SIM-Sync's view graph: partners per frame (`None`: every pair that
    /// shares enough tracks).
    pub neighbours: Option<usize>,
    /// GNC's noise bound: the largest residual of an inlier, in the depth's
    /// units (metres for sensor depth).
    pub noise_bound: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            points: 5000,
            query_every: 20,
            lift: LiftOptions::default(),
            until: Until::Splats,
            splat_iterations: 7000,
            eval_every: 8,
            sh_degree: 3,
            max_frames: None,
            video: true,
            neighbours: Some(8),
            noise_bound: 0.01,
        }
    }
}

/// What a run reports (`report.json`).
#[derive(Clone, Debug, Default)]
pub struct RunReport {
    /// Frames.
    pub frames: usize,
    /// Seconds per stage, in order.
    pub seconds: Vec<(&'static str, f64)>,
    /// Whether each stage was reused from the cache.
    pub reused: Vec<(&'static str, bool)>,
    /// Lifting's filter counts.
    pub lift: LiftStats,
    /// SIM-Sync's certificate: smallest eigenvalue, duality gap, certified.
    pub certificate: Option<(f64, f64, bool)>,
    /// Frames posed.
    pub posed: usize,
    /// ATE RMSE (Sim(3)-aligned), metres of the ground truth, and the
    /// ground-truth path length.
    pub ate: Option<(f64, f64)>,
    /// RPE over 10 frames: rotation RMSE in degrees, translation RMSE.
    pub rpe10: Option<(f64, f64)>,
    /// Held-out PSNR and SSIM of the splats.
    pub splat_quality: Option<(f64, f64)>,
    /// Splats.
    pub splats: usize,
}

impl RunReport {
    /// The report as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let l = &self.lift;
        serde_json::json!({
            "frames": self.frames,
            "seconds": self.seconds.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "reused": self.reused.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "lift": {"observations": l.observations, "no_depth": l.no_depth, "too_far": l.too_far,
                     "discontinuity": l.discontinuity, "two_view": l.two_view, "kept": l.kept},
            "certificate": self.certificate.map(|(lm, gap, c)| serde_json::json!({"lambda_min": lm, "gap": gap, "certified": c})),
            "posed_frames": self.posed,
            "ate_rmse_m": self.ate.map(|a| a.0), "path_length_m": self.ate.map(|a| a.1),
            "ate_percent_of_path": self.ate.map(|(a, l)| 100.0 * a / l.max(1e-12)),
            "rpe10_rotation_deg": self.rpe10.map(|r| r.0), "rpe10_translation_m": self.rpe10.map(|r| r.1),
            "held_out_psnr": self.splat_quality.map(|q| q.0), "held_out_ssim": self.splat_quality.map(|q| q.1),
            "splats": self.splats,
        })
    }
}

/// A TUM RGB-D folder (frames, calibration, sensor depth, ground truth for
/// the report only).
struct Input {
    root: PathBuf,
    data: TumDataset,
    frames: Vec<RgbImage>,
    stems: Vec<String>,
    timestamps: Vec<f64>,
}

fn open_input(input: &Path, max_frames: Option<usize>) -> Result<Input, PipelineError> {
    let e = err("input");
    if !input.join("rgb.txt").is_file() {
        return Err(e(format!(
            "{} is not a TUM RGB-D folder (rgb.txt, depth.txt, calibration.txt): `run` reads \
             those with sensor depth; `splatting-tapir synth` makes one",
            input.display()
        )));
    }
    let data = TumDataset::open(input).map_err(|x| e(x.to_string()))?;
    let n = max_frames.unwrap_or(usize::MAX).min(data.frames.len());
    let mut frames = Vec::with_capacity(n);
    for i in 0..n {
        frames.push(data.read_rgb(i).map_err(|x| e(x.to_string()))?);
    }
    let stems = data.frames[..n]
        .iter()
        .map(|f| {
            f.rgb
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    let timestamps = data.frames[..n].iter().map(|f| f.timestamp).collect();
    Ok(Input {
        root: input.to_path_buf(),
        data,
        frames,
        stems,
        timestamps,
    })
}

/// Runs the pipeline on a TUM RGB-D folder `input` (KLT tracks, the sensor's
/// depth) into `out`; `log` gets one line per stage.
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
    let inp = open_input(input, options.max_frames)?;
    let camera = inp.data.camera;
    let t = inp.frames.len();
    report.frames = t;
    log(&format!(
        "{t} frames of {}x{} from {} (tracker: KLT, depth: sensor), intrinsics from calibration",
        camera.width,
        camera.height,
        inp.root.display()
    ));
    let input_key = serde_json::json!({
        "input": input.canonicalize().unwrap_or(input.to_path_buf()), "frames": t,
        "rgb_list_fnv1a": fnv1a_bytes(&std::fs::read(inp.root.join("rgb.txt")).unwrap_or_default()),
    });
    // Stage 1: tracks.
    let started = Instant::now();
    let tracks_key = serde_json::json!({"input": input_key, "tracker": "klt", "points": options.points, "query_every": options.query_every, "version": 1});
    let stage_dir = out.join("stages/tracks");
    let mut cache = StageCache::open(&stage_dir, "tracks", &tracks_key)
        .map_err(|x| err("tracks")(x.to_string()))?;
    let clip = Clip::new(inp.frames.clone()).map_err(|x| err("tracks")(x.to_string()))?;
    let names = files::outputs(true);
    let cached = (|| {
        names.iter().all(|o| cache.reusable(o)).then_some(())?;
        let q = crate::npy::decode_f32(&cache.read(files::OUTPUTS[4])?).ok()?;
        files::decode_klt(
            &cache.read(files::OUTPUTS[0])?,
            &cache.read(files::OUTPUTS[3])?,
            q.0[0],
            t,
        )
        .ok()
    })();
    let tracks: Tracks = match cached {
        Some(tr) => {
            report.reused.push(("tracks", true));
            tr
        }
        None => {
            let frames: Vec<usize> = (0..t).step_by(options.query_every.max(1)).collect();
            let per = options.points.div_ceil(frames.len().max(1));
            let queries = corner_queries(ctx, &clip, &frames, per, &CornerOptions::default())
                .map_err(|x| err("tracks")(x.to_string()))?;
            if queries.is_empty() {
                return Err(err("tracks")(
                    "no corners found: the frames have no texture to track".into(),
                ));
            }
            let tr = Klt::default()
                .track(ctx, &clip, &queries)
                .map_err(|x| err("tracks")(x.to_string()))?;
            for (name, bytes) in files::encode(&tr, &queries) {
                if names.contains(&name) {
                    cache
                        .write(name, &bytes)
                        .map_err(|x| err("tracks")(x.to_string()))?;
                }
            }
            report.reused.push(("tracks", false));
            tr
        }
    };
    let visible = VisibleTracks::new(&tracks, clip.size());
    report
        .seconds
        .push(("tracks", started.elapsed().as_secs_f64()));
    log(&format!(
        "tracks: {} points, {} visible observations",
        tracks.points,
        visible.len()
    ));
    if options.until == Until::Tracks {
        return finish(out, report);
    }
    // Stage 2: depth (the sensor's, read from the dataset).
    let started = Instant::now();
    let mut depths: Vec<DepthMap> = Vec::with_capacity(t);
    for i in 0..t {
        let d = inp
            .data
            .read_depth(i)
            .map_err(|x| err("depth")(x.to_string()))?;
        depths.push(d.ok_or_else(|| {
            err("depth")(format!(
                "frame {i} ({}) has no associated depth map in depth.txt",
                inp.stems[i]
            ))
        })?);
    }
    report
        .seconds
        .push(("depth", started.elapsed().as_secs_f64()));
    report.reused.push(("depth", false));
    if options.until == Until::Depth {
        return finish(out, report);
    }
    // Stage 3: lifting and SIM-Sync.
    let started = Instant::now();
    let (observations, stats) = lift(&visible, &depths, &camera, &options.lift);
    report.lift = stats;
    log(&format!(
        "lifting: {} observations, {} without depth, {} too far, {} on discontinuities, {} failed the two-view check, {} kept",
        stats.observations, stats.no_depth, stats.too_far, stats.discontinuity, stats.two_view, stats.kept
    ));
    if stats.kept == 0 {
        return Err(err("lifting")(format!(
            "none of the {} observations was kept ({} without depth, {} too far, {} on \
             discontinuities, {} failed the two-view check): check the depth maps (holes or \
             zeros everywhere?) and the maximum depth",
            stats.observations, stats.no_depth, stats.too_far, stats.discontinuity, stats.two_view
        )));
    }
    let config = SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: 12,
            temporal_window: None,
            max_neighbours: options.neighbours,
        },
        gnc: Some(GncOptions::new(options.noise_bound)),
        ..SimSyncConfig::default()
    };
    let recs = synchronize(&observations, &config).map_err(|x| {
        err("poses")(format!(
            "{x} (too few shared tracks between frames: more --points, or less motion per frame)"
        ))
    })?;
    let rec = &recs[0];
    let cert = &rec.report.certificate;
    report.certificate = Some((
        cert.lambda_min,
        cert.dual_value - cert.objective,
        cert.certified,
    ));
    report.posed = rec.frames.len();
    let mut estimate = Trajectory::default();
    for (k, &f) in rec.frames.iter().enumerate() {
        estimate.timestamps.push(inp.timestamps[f]);
        estimate.poses.push(rec.poses[k].pose());
    }
    write_atomically(&out.join("trajectory.txt"), estimate.to_tum().as_bytes())
        .map_err(|x| err("poses")(x.to_string()))?;
    // The coloured cloud: each fused track's colour where it was first seen.
    let mut cloud = Vec::new();
    for p in &rec.points {
        let first = (0..t).find_map(|f| {
            visible.frames[f]
                .iter()
                .find(|o| o.track == p.track)
                .map(|o| (f, o))
        });
        let color = first
            .map(|(f, o)| {
                inp.frames[f]
                    .get_pixel(
                        (o.x as u32).min(camera.width - 1),
                        (o.y as u32).min(camera.height - 1),
                    )
                    .0
            })
            .unwrap_or([128; 3]);
        cloud.push((p.position, color));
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
    write_exports(out, &inp, &camera, rec.frames.as_slice(), &estimate, &cloud)
        .map_err(|x| err("export")(x.to_string()))?;
    if let Some(gt) = &inp.data.groundtruth {
        let (reference, est) = gt.associate(&estimate, 0.02);
        if reference.len() >= 3 {
            let ape = absolute_error(&reference, &est, Alignment::Sim3)
                .map_err(|x| err("evaluation")(x.to_string()))?;
            let length: f64 = reference
                .poses
                .windows(2)
                .map(|w| (w[1].translation - w[0].translation).length())
                .sum();
            report.ate = Some((ape.translation_stats.rmse, length));
            let aligned = crate::eval::align(&reference, &est, Alignment::Sim3)
                .map_err(|x| err("evaluation")(x.to_string()))?;
            if reference.len() > 10 {
                let rpe = relative_error(&reference, &aligned, 10)
                    .map_err(|x| err("evaluation")(x.to_string()))?;
                report.rpe10 = Some((rpe.rotation_stats.rmse, rpe.translation_stats.rmse));
            }
            crate::eval::plot::write_plot(
                &out.join("trajectory.eval.png"),
                &reference,
                &aligned,
                &ape.translation,
                "estimate vs ground truth (Sim(3) aligned)",
            )
            .map_err(|x| err("evaluation")(x.to_string()))?;
        }
    }
    report
        .seconds
        .push(("poses", started.elapsed().as_secs_f64()));
    log(&format!(
        "poses: {} of {t} frames, certificate λ_min {:.2e} ({}){}",
        report.posed,
        cert.lambda_min,
        if cert.certified {
            "certified"
        } else {
            "not certified"
        },
        report
            .ate
            .map(|(a, l)| format!(
                ", ATE {a:.4} m ({:.3} % of the {l:.2} m path)",
                100.0 * a / l
            ))
            .unwrap_or_default()
    ));
    if options.until == Until::Poses {
        return finish(out, report);
    }
    // Stage 4: splats from the estimated poses and the depth points.
    let started = Instant::now();
    let pose_of: std::collections::HashMap<usize, Pose> = rec
        .frames
        .iter()
        .copied()
        .zip(estimate.poses.iter().copied())
        .collect();
    let mut views = Vec::new();
    let mut seeds = Vec::new();
    for (f, pose) in rec.frames.iter().map(|f| (*f, pose_of[f])) {
        views.push(make_view(
            inp.stems[f].clone(),
            inp.frames[f].clone(),
            &camera,
            &pose,
            1,
        ));
        if f % 5 == 0 {
            seeds.extend(depth_points(
                &depths[f],
                &inp.frames[f],
                &camera,
                &pose,
                4000,
            ));
        }
    }
    let scene = Scene::new(views, seeds);
    let (train, test) = scene.split(options.eval_every);
    let config = TrainConfig {
        iterations: options.splat_iterations,
        sh_degree: options.sh_degree,
        ..TrainConfig::default()
    };
    let splat_dir = out.join("stages/splats");
    let splat_key = serde_json::json!({"poses": fnv1a_bytes(estimate.to_tum().as_bytes()), "iterations": options.splat_iterations,
        "sh": options.sh_degree, "eval_every": options.eval_every, "tracks": tracks_key, "version": 1});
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
                .map(|&i| Target::upload(ctx, &scene.views[i].image))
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

/// The COLMAP model (`sparse/0/`, `images/`) and `transforms.json` of the estimate.
fn write_exports(
    out: &Path,
    inp: &Input,
    camera: &Camera,
    frames: &[usize],
    estimate: &Trajectory,
    cloud: &[(DVec3, [u8; 3])],
) -> Result<(), FileError> {
    let images = out.join("images");
    std::fs::create_dir_all(&images).map_err(|e| FileError::io(&images, e))?;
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
        write_png(&images.join(&name), &inp.frames[f])?;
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
    std::fs::create_dir_all(&sparse).map_err(|e| FileError::io(&sparse, e))?;
    model.write(&sparse)?;
    transforms.write(&out.join("transforms.json"))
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
