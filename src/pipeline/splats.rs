//! The splats stage: Gaussian splats trained from the estimated poses
//! through the library's one training loop ([`crate::splat::fit`]), seeded
//! by points of the depth maps, each frame's depth brought to the world's
//! scale by its Sim(3); then the held-out views rendered and scored. The
//! trained splats are cached (`stages/splats/splats.ply`) by the hash of
//! the frames, poses and options, and training saves a checkpoint there
//! that a killed run resumes from.

use std::collections::HashMap;
use std::time::Instant;

use super::depth::{DepthChoice, DepthStageOutput};
use super::input::RunInput;
use super::outputs::OutputLayout;
use super::poses::PosesOutput;
use super::{err, PipelineError, StageCache};
use crate::fileio::{write_png, OutputFolder};
use crate::geometry::camera::sample_rgb;
use crate::gpu::GpuContext;
use crate::seeded::fnv1a_bytes;
use crate::splat::fit::{evaluate, fit, Checkpoints, FitEvent, FitOptions, Resume};
use crate::splat::scene::{depth_points, make_view, Scene};
use crate::splat::train::{DepthWeight, TrainConfig};
use crate::splat::{ply, HostSplats, Rasterizer, Splats};

/// How the splats are trained.
#[derive(Clone, Debug, PartialEq)]
pub struct SplatOptions {
    /// Training steps.
    pub iterations: usize,
    /// Hold out every K-th frame from training (0: none).
    pub eval_every: usize,
    /// Highest SH degree.
    pub sh_degree: usize,
    /// Initial weight of the depth term on each frame's depth map; 0: off.
    pub depth_loss: f32,
    /// Seed of the view order and the densification.
    pub seed: u64,
    /// Steps between checkpoints (a killed run resumes from the last).
    pub checkpoint_every: usize,
    /// Train on the frames downscaled this many times per side (`None`:
    /// the smallest factor that brings the longer side to
    /// [`MAX_TRAINING_SIDE`] or below, as INRIA's 3DGS caps at 1.6K).
    pub downscale: Option<usize>,
}

/// The longest side splats train at unless told otherwise.
pub const MAX_TRAINING_SIDE: u32 = 1600;

impl SplatOptions {
    /// The downscale factor for frames of `size`.
    pub fn factor(&self, size: (u32, u32)) -> usize {
        self.downscale
            .unwrap_or_else(|| size.0.max(size.1).div_ceil(MAX_TRAINING_SIDE) as usize)
            .max(1)
    }
}

impl Default for SplatOptions {
    fn default() -> Self {
        Self {
            iterations: 7000,
            eval_every: 8,
            sh_degree: 3,
            depth_loss: 1.0,
            seed: 0,
            checkpoint_every: 500,
            downscale: None,
        }
    }
}

/// What the splats stage hands on.
pub struct SplatsOutput {
    /// The splats, on the GPU (the fly-through renders them).
    pub splats: Splats,
    /// How many.
    pub count: usize,
    /// Held-out PSNR and SSIM, when views were held out.
    pub quality: Option<(f64, f64)>,
    /// Whether they came from the cache.
    pub reused: bool,
    /// FNV-1a of the splats' PLY bytes: what a later stage rendering them
    /// keys its cache on.
    pub fingerprint: u64,
}

/// What the splats are trained from: the earlier stages' outputs.
pub struct SplatInputs<'a> {
    /// The frames and camera.
    pub input: &'a RunInput,
    /// Each frame's depth map.
    pub depth: &'a DepthStageOutput,
    /// Where the depth came from.
    pub source: &'a DepthChoice,
    /// The poses and their Sim(3) scales.
    pub poses: &'a PosesOutput,
}

/// Trains (or reuses) the splats, writes `splats.ply` and the held-out
/// renders into `folder`.
pub fn splat_stage(
    ctx: &GpuContext,
    from: &SplatInputs,
    options: &SplatOptions,
    folder: &mut OutputFolder,
    log: &mut dyn FnMut(&str),
) -> Result<SplatsOutput, PipelineError> {
    let (inp, depth, source, poses) = (from.input, from.depth, from.source, from.poses);
    let fail = |x: String| err("splats")(x);
    let camera = inp.camera;
    let rec = &poses.rec;
    let factor = options.factor(inp.size());
    if factor > 1 {
        let (w, h) = inp.size();
        log(&format!(
            "splats: training on the {w}x{h} frames downscaled {factor} times ({}x{}; \
             --splat-downscale)",
            w as usize / factor,
            h as usize / factor
        ));
    }
    let mut views = Vec::new();
    let mut seeds = Vec::new();
    // Without dense depth the seeds are the fused track points, as COLMAP
    // + 3DGS start from SfM points, each coloured by the first posed frame
    // that sees it.
    let fused: HashMap<u32, usize> = rec
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| (p.track, i))
        .collect();
    let mut seeded = vec![false; poses.fused.len()];
    for (k, &f) in rec.frames.iter().enumerate() {
        let pose = poses.estimate.poses[k];
        let frame = inp.frame(f)?;
        if !depth.is_dense() {
            let to_camera = pose.rotation.transpose();
            for track in &poses.observations[f].tracks {
                let Some(&i) = fused.get(track) else { continue };
                let x = poses.fused[i];
                let colour = camera
                    .project(to_camera * (x - pose.translation))
                    .and_then(|px| sample_rgb(&frame, px));
                if let (false, Some(c)) = (seeded[i], colour) {
                    seeded[i] = true;
                    seeds.push((x, c.map(|v| v as f32 / 255.0)));
                }
            }
            views.push(make_view(
                inp.stems[f].clone(),
                frame,
                &camera,
                &pose,
                factor,
            ));
            continue;
        }
        // A frame's depth is in its own units: Sim(3)'s scale maps them to the world's.
        let mut map = depth.map(f)?;
        let scale = rec.poses[k].scale as f32;
        map.data.iter_mut().for_each(|z| *z *= scale);
        if f % 5 == 0 {
            seeds.extend(depth_points(&map, &frame, &camera, &pose, 4000));
        }
        let view = make_view(inp.stems[f].clone(), frame, &camera, &pose, factor);
        views.push(if options.depth_loss > 0.0 {
            view.with_depth(&map, &camera)
        } else {
            view
        });
    }
    let scene = Scene::new(views, seeds);
    let (train, test) = scene.split(options.eval_every);
    let config = TrainConfig {
        iterations: options.iterations,
        sh_degree: options.sh_degree,
        depth_weight: DepthWeight::starting_at(options.depth_loss),
        seed: options.seed,
        ..TrainConfig::default()
    };
    let dir = OutputLayout::stage(folder.path(), "splats");
    let scales: Vec<u8> = rec
        .poses
        .iter()
        .flat_map(|p| p.scale.to_le_bytes())
        .collect();
    let key = serde_json::json!({
        "frames_fnv1a": inp.frames_hash, "poses_fnv1a": fnv1a_bytes(poses.estimate.to_tum().as_bytes()),
        "scales_fnv1a": fnv1a_bytes(&scales), "depth": source.name(),
        "iterations": options.iterations, "sh": options.sh_degree, "seed": options.seed,
        "eval_every": options.eval_every, "depth_loss": options.depth_loss, "version": 4,
        "downscale": factor,
    });
    let mut cache = StageCache::open(&dir, "splats", &key).map_err(|x| fail(x.to_string()))?;
    let cached = cache
        .read("splats.ply")
        .and_then(|b| ply::decode_ply(&b, &dir.join("splats.ply")).ok());
    let reused = cached.is_some();
    let host = match cached {
        Some(h) => h,
        None => {
            let checkpoint = dir.join("checkpoint.safetensors");
            let every_tenth = options.iterations.div_ceil(10).max(1);
            let started = Instant::now();
            let mut first = 0;
            let fitted = fit(
                ctx,
                &scene,
                &train,
                &|| HostSplats::from_points(&scene.points, 0),
                &FitOptions {
                    config,
                    checkpoints: Some(Checkpoints {
                        path: checkpoint.clone(),
                        every: options.checkpoint_every.max(1),
                        key: format!("{:016x}", cache.key()),
                        // Every checkpoint in the stage folder is the
                        // pipeline's: one of other inputs is stale.
                        on_other: Resume::Restart,
                    }),
                    report_every: every_tenth,
                },
                &mut |e| match e {
                    FitEvent::Resumed { step, splats } => {
                        first = step;
                        log(&format!(
                            "splats: resuming at step {step} with {splats} splats"
                        ));
                    }
                    FitEvent::Step(s) if s.step % every_tenth == 0 => {
                        let rate =
                            (s.step - first) as f64 / started.elapsed().as_secs_f64().max(1e-9);
                        log(&format!(
                            "splats: step {}/{}{}, {} splats, {rate:.1} steps/s, {:.0} s left",
                            s.step,
                            options.iterations,
                            s.loss.map(|l| format!(", loss {l:.4}")).unwrap_or_default(),
                            s.splats,
                            (options.iterations - s.step) as f64 / rate.max(1e-9)
                        ));
                    }
                    _ => {}
                },
            )
            .map_err(|x| fail(x.to_string()))?;
            let h = fitted
                .trainer
                .splats()
                .download(ctx)
                .map_err(|x| fail(x.to_string()))?;
            cache
                .write("splats.ply", &ply::encode_ply(&h))
                .map_err(|x| fail(x.to_string()))?;
            // The splats are cached: the checkpoint (three times their size,
            // with Adam's moments) has done its work.
            let _ = std::fs::remove_file(&checkpoint);
            h
        }
    };
    let bytes = ply::encode_ply(&host);
    crate::fileio::write_atomically(
        &folder
            .claim(OutputLayout::SPLATS)
            .map_err(|x| fail(x.to_string()))?,
        &bytes,
    )
    .map_err(|x| fail(x.to_string()))?;
    let splats = Splats::upload(ctx, &host).map_err(|x| fail(x.to_string()))?;
    let rast = Rasterizer::new(ctx, config.render);
    let evaluation = evaluate(ctx, &rast, &splats, &scene, &test, &mut |v, img| {
        write_png(&folder.claim(&OutputLayout::render(&v.name))?, img)
    })
    .map_err(|x| fail(x.to_string()))?;
    Ok(SplatsOutput {
        count: host.len(),
        splats,
        quality: evaluation.psnr().zip(evaluation.ssim()),
        reused,
        fingerprint: fnv1a_bytes(&bytes),
    })
}
