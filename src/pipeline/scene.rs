//! The `splat` command's stage: 3D Gaussian splats trained on a posed
//! dataset (a TUM RGB-D folder, a COLMAP model, a transforms.json) with
//! every K-th view held out, through the same [`fit`] and [`evaluate`] the
//! run's splat stage calls; it writes `splats.ply`, the held-out renders,
//! `metrics.json` and the trainer's checkpoint.

use std::path::{Path, PathBuf};

use super::PipelineError;
use crate::fileio::{write_atomically, write_png, OutputFolder};
use crate::gpu::GpuContext;
use crate::splat::fit::{evaluate, fit, run_key, Checkpoints, FitEvent, FitOptions, Resume};
use crate::splat::scene::{MissingImages, Scene, SceneSource};
use crate::splat::train::{random_in_frusta, DepthWeight, Strategy, TrainConfig};
use crate::splat::{ply, HostSplats, RenderOptions, SplatCamera};

/// How the `splat` command trains.
#[derive(Clone, Debug)]
pub struct SceneOptions {
    /// The COLMAP model's images (`None`: `images/` beside it).
    pub images: Option<PathBuf>,
    /// Training steps.
    pub iterations: usize,
    /// Images downscaled this many times per side.
    pub downscale: usize,
    /// Train on the images that exist when the model names missing ones.
    pub skip_missing_images: bool,
    /// Highest SH degree (0–3).
    pub sh_degree: usize,
    /// Densification.
    pub strategy: Strategy,
    /// Hold out every K-th view (0: none).
    pub eval_every: usize,
    /// Seed of the view order, the densification and random points.
    pub seed: u64,
    /// The background colour.
    pub background: [f32; 3],
    /// Mip-Splatting's 2D filter.
    pub antialiased: bool,
    /// Initial points at most.
    pub max_points: usize,
    /// Splats placed at random in the training cameras' frusta when the
    /// scene has no points (an instant-ngp `transforms.json`).
    pub random_points: usize,
    /// The depth term's starting weight (0: off).
    pub depth_loss: f32,
    /// Continue from the folder's checkpoint (else it is removed first).
    pub resume: bool,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
}

/// What the stage reports as it goes.
pub enum SceneEvent<'a> {
    /// The scene loaded, in words.
    Loaded(&'a str),
    /// The trainer's progress.
    Fit(FitEvent),
}

/// What the stage measured.
pub struct SceneResult {
    /// Splats at the end.
    pub splats: usize,
    /// Held-out views.
    pub test_views: usize,
    /// Seconds per training step.
    pub seconds_per_step: f64,
    /// Held-out PSNR (dB) and SSIM (`None`: no view held out).
    pub quality: Option<(f64, f64)>,
    /// Held-out depth AbsRel where the views have depth.
    pub depth_abs_rel: Option<f64>,
}

fn fail(msg: impl ToString) -> PipelineError {
    PipelineError {
        stage: "splat",
        msg: msg.to_string(),
    }
}

/// Trains on the views of `input` and writes the outputs into `folder`.
pub fn train_scene(
    ctx: &GpuContext,
    input: &Path,
    options: &SceneOptions,
    folder: &mut OutputFolder,
    progress: &mut dyn FnMut(SceneEvent),
) -> Result<SceneResult, PipelineError> {
    let o = options;
    if o.sh_degree > 3 {
        return Err(fail(format!(
            "--sh-degree {}: SH degrees go up to 3",
            o.sh_degree
        )));
    }
    if o.iterations == 0 {
        return Err(fail("--iterations must be at least 1"));
    }
    let source = SceneSource::detect(input, o.images.as_deref()).map_err(fail)?;
    let missing = match o.skip_missing_images {
        true => MissingImages::Skip,
        false => MissingImages::Refuse,
    };
    let scene = Scene::load(&source, o.downscale, o.max_points, missing).map_err(fail)?;
    let (train, test) = scene.split(o.eval_every);
    if train.is_empty() {
        return Err(fail(format!(
            "{} views with --eval-every {} leave none to train on",
            scene.views.len(),
            o.eval_every
        )));
    }
    let size = scene.views[0].camera.size;
    let depth_views = scene.views.iter().filter(|v| v.depth.is_some()).count();
    progress(SceneEvent::Loaded(&format!(
        "{} views at {size} ({} train, {} held out), {} initial points, extent {:.3}, {}",
        scene.views.len(),
        train.len(),
        test.len(),
        scene.points.len(),
        scene.extent,
        match (depth_views, o.depth_loss > 0.0) {
            (0, _) => "no depth maps".to_string(),
            (n, true) => format!("depth term on {n} views (weight {})", o.depth_loss),
            (n, false) => format!("{n} depth maps, depth term off"),
        }
    )));
    let config = TrainConfig {
        iterations: o.iterations,
        sh_degree: o.sh_degree,
        strategy: o.strategy,
        render: RenderOptions {
            background: o.background,
            antialiased: o.antialiased,
            ..RenderOptions::default()
        },
        seed: o.seed,
        depth_weight: DepthWeight::starting_at(o.depth_loss),
        ..TrainConfig::default()
    };
    let checkpoints = Checkpoints {
        path: folder.claim("checkpoint.safetensors").map_err(fail)?,
        every: o.checkpoint_every.max(1),
        key: run_key(&scene, &train, &config),
        on_other: Resume::Refuse,
    };
    // Without `resume` a checkpoint is not read: the run starts over.
    if !o.resume && checkpoints.path.exists() {
        std::fs::remove_file(&checkpoints.path).map_err(fail)?;
    }
    let init = || {
        if scene.points.is_empty() {
            let cams: Vec<SplatCamera> = train.iter().map(|&i| scene.views[i].camera).collect();
            random_in_frusta(&cams, o.random_points, scene.extent, o.seed)
        } else {
            HostSplats::from_points(&scene.points, 0)
        }
    };
    let fit_options = FitOptions {
        config,
        checkpoints: Some(checkpoints),
        report_every: 100,
    };
    let fitted = fit(ctx, &scene, &train, &init, &fit_options, &mut |e| {
        progress(SceneEvent::Fit(e))
    })
    .map_err(fail)?;
    let per_step = fitted.seconds_per_step();
    let trainer = &fitted.trainer;
    let host = trainer.splats().download(ctx).map_err(fail)?;
    ply::write_ply(&folder.claim("splats.ply").map_err(fail)?, &host).map_err(fail)?;
    let rasterizer = trainer.rasterizer(ctx);
    let evaluation = evaluate(
        ctx,
        &rasterizer,
        trainer.splats(),
        &scene,
        &test,
        &mut |v, img| write_png(&folder.claim(&format!("renders/test/{}.png", v.name))?, img),
    )
    .map_err(fail)?;
    let report = serde_json::json!({
        "input": input, "views": scene.views.len(), "train_views": train.len(),
        "test_views": test.len(), "eval_every": o.eval_every, "width": size.width, "height": size.height,
        "iterations": o.iterations, "splats": host.len(), "sh_degree": o.sh_degree,
        "strategy": match o.strategy { Strategy::Default(_) => "Default", Strategy::Mcmc(_) => "Mcmc" }, "seconds": fitted.seconds, "seconds_per_iteration": per_step,
        "psnr": evaluation.psnr(), "ssim": evaluation.ssim(), "depth_abs_rel": evaluation.depth_abs_rel(),
        "depth_loss": o.depth_loss, "test": evaluation.to_json(), "adapter": ctx.adapter_info().name,
    });
    let json = serde_json::to_string_pretty(&report).map_err(fail)?;
    write_atomically(
        &folder.claim("metrics.json").map_err(fail)?,
        json.as_bytes(),
    )
    .map_err(fail)?;
    Ok(SceneResult {
        splats: host.len(),
        test_views: test.len(),
        seconds_per_step: per_step,
        quality: evaluation.psnr().zip(evaluation.ssim()),
        depth_abs_rel: evaluation.depth_abs_rel(),
    })
}
