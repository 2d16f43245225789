//! `splatting-tapir splat`: trains 3D Gaussian splats from posed images
//! (a TUM RGB-D folder, a COLMAP text model, a nerfstudio transforms.json),
//! holding out every K-th frame, and writes `splats.ply`, the held-out
//! renders, `metrics.json` and a checkpoint that `--resume` continues.

use std::path::PathBuf;

use anyhow::bail;

use super::progress::StepProgress;
use splatting_tapir::fileio::{write_atomically, write_png, OutputFolder};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::splat::fit::{evaluate, fit, run_key, Checkpoints, FitOptions, Resume};
use splatting_tapir::splat::scene::{MissingImages, Scene, SceneSource};
use splatting_tapir::splat::train::{
    random_in_frusta, DefaultStrategy, DepthWeight, McmcStrategy, Strategy, TrainConfig,
};
use splatting_tapir::splat::{ply, HostSplats, RenderOptions, SplatCamera};

/// Densification strategies, as the command line names them.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum StrategyArg {
    /// INRIA's clone / split / prune with opacity resets.
    Default,
    /// gsplat's MCMC relocation with a splat cap (--max-splats).
    Mcmc,
}

/// Options of the `splat` command.
#[derive(clap::Args)]
pub struct SplatArgs {
    /// A TUM RGB-D folder, a COLMAP text model folder, or a transforms.json.
    input: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Folder of the COLMAP model's images (default: images/ beside it).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Training steps (INRIA: 30,000).
    #[arg(long, default_value_t = 30_000)]
    iterations: usize,
    /// Train on images downscaled this many times per side.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    downscale: u32,
    /// Train on the images that exist when the model names some that do not
    /// (default: refuse, naming them).
    #[arg(long)]
    skip_missing_images: bool,
    /// Highest SH degree (0-3), raised one degree per 1,000 steps.
    #[arg(long, default_value_t = 3)]
    sh_degree: usize,
    /// Densification strategy.
    #[arg(long, value_enum, default_value_t = StrategyArg::Default)]
    strategy: StrategyArg,
    /// Most splats (the MCMC budget).
    #[arg(long, default_value_t = 1_000_000)]
    max_splats: usize,
    /// Hold out every K-th frame (0, K, 2K, ...) for evaluation; 0 holds out none.
    #[arg(long, default_value_t = 8)]
    eval_every: usize,
    /// Seed of the view order and the densification.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Background colour r,g,b in 0..1 (INRIA: black).
    #[arg(long, value_parser = parse_rgb, default_value = "0,0,0")]
    background: [f32; 3],
    /// gsplat's antialiased rendering (Mip-Splatting's 2D filter).
    #[arg(long)]
    antialiased: bool,
    /// Initial points at most (from the depth maps or the model's points).
    #[arg(long, default_value_t = 100_000)]
    max_points: usize,
    /// Weight of the depth term on views with a depth map (a TUM RGB-D
    /// input), decaying log-linearly to a hundredth of it (INRIA's depth
    /// regularisation); 0 turns it off.
    #[arg(long, default_value_t = 1.0, value_parser = parse_weight)]
    depth_loss: f32,
    /// Continue from <out>/checkpoint.safetensors (refused when it was
    /// written for other views or options).
    #[arg(long)]
    resume: bool,
    /// Write into a non-empty folder that `splat` did not make (files of the
    /// same name are replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 1000)]
    checkpoint_every: usize,
}

/// Parses a loss weight: a finite number, 0 or more.
pub fn parse_weight(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(w) if w >= 0.0 && w.is_finite() => Ok(w),
        _ => Err(format!("'{s}': expected a weight of 0 or more")),
    }
}

/// Parses `r,g,b` in 0..1.
pub fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f32>()
                .map_err(|_| format!("'{x}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    match v[..] {
        [r, g, b] if v.iter().all(|c| (0.0..=1.0).contains(c)) => Ok([r, g, b]),
        _ => Err(format!("'{s}': expected r,g,b with each in 0..1")),
    }
}

/// Runs the command: the output folder is checked first, and removed
/// again if the command fails before writing anything into it.
pub fn run(ctx: &GpuContext, a: SplatArgs) -> anyhow::Result<()> {
    let mut folder = OutputFolder::open(&a.out, Some(&a.input), "splat", a.overwrite)?;
    run_in(ctx, &a, &mut folder)?;
    folder.finish()?;
    Ok(())
}

fn run_in(ctx: &GpuContext, a: &SplatArgs, folder: &mut OutputFolder) -> anyhow::Result<()> {
    if a.sh_degree > 3 {
        bail!("--sh-degree {}: SH degrees go up to 3", a.sh_degree);
    }
    if a.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let source = SceneSource::detect(&a.input, a.images.as_deref())?;
    let missing = if a.skip_missing_images {
        MissingImages::Skip
    } else {
        MissingImages::Refuse
    };
    let scene = Scene::load(&source, a.downscale as usize, a.max_points, missing)?;
    let (train, test) = scene.split(a.eval_every);
    if train.is_empty() {
        bail!(
            "{} views with --eval-every {} leave none to train on",
            scene.views.len(),
            a.eval_every
        );
    }
    let size = scene.views[0].camera.size;
    let depth_views = scene.views.iter().filter(|v| v.depth.is_some()).count();
    eprintln!(
        "{} views at {size} ({} train, {} held out), {} initial points, extent {:.3}, {}",
        scene.views.len(),
        train.len(),
        test.len(),
        scene.points.len(),
        scene.extent,
        match (depth_views, a.depth_loss > 0.0) {
            (0, _) => "no depth maps".to_string(),
            (n, true) => format!("depth term on {n} views (weight {})", a.depth_loss),
            (n, false) => format!("{n} depth maps, depth term off"),
        }
    );
    let config = TrainConfig {
        iterations: a.iterations,
        sh_degree: a.sh_degree,
        strategy: match a.strategy {
            StrategyArg::Default => Strategy::Default(DefaultStrategy::default()),
            StrategyArg::Mcmc => Strategy::Mcmc(McmcStrategy {
                cap: a.max_splats,
                ..McmcStrategy::default()
            }),
        },
        render: RenderOptions {
            background: a.background,
            antialiased: a.antialiased,
            ..RenderOptions::default()
        },
        seed: a.seed,
        depth_weight: DepthWeight::starting_at(a.depth_loss),
        ..TrainConfig::default()
    };
    let checkpoints = Checkpoints {
        path: folder.claim("checkpoint.safetensors")?,
        every: a.checkpoint_every.max(1),
        key: run_key(&scene, &train, &config),
        on_other: Resume::Refuse,
    };
    // Without --resume a checkpoint is not read: the run starts over.
    if !a.resume && checkpoints.path.exists() {
        std::fs::remove_file(&checkpoints.path)?;
    }
    let init = || {
        if scene.points.is_empty() {
            let cams: Vec<SplatCamera> = train.iter().map(|&i| scene.views[i].camera).collect();
            random_in_frusta(&cams, 100_000.min(a.max_splats), scene.extent, a.seed)
        } else {
            HostSplats::from_points(&scene.points, 0)
        }
    };
    let mut bar = StepProgress::new(a.iterations);
    let fitted = fit(
        ctx,
        &scene,
        &train,
        &init,
        &FitOptions {
            config,
            checkpoints: Some(checkpoints),
            report_every: 100,
        },
        &mut |e| bar.event(e),
    )?;
    bar.finish();
    let per_step = fitted.seconds_per_step();
    let trainer = &fitted.trainer;
    // Outputs.
    let host = trainer.splats().download(ctx)?;
    ply::write_ply(&folder.claim("splats.ply")?, &host)?;
    let rasterizer = trainer.rasterizer(ctx);
    let evaluation = evaluate(
        ctx,
        &rasterizer,
        trainer.splats(),
        &scene,
        &test,
        &mut |v, img| write_png(&folder.claim(&format!("renders/test/{}.png", v.name))?, img),
    )?;
    let report = serde_json::json!({
        "input": a.input, "views": scene.views.len(), "train_views": train.len(),
        "test_views": test.len(), "eval_every": a.eval_every, "width": size.width, "height": size.height,
        "iterations": a.iterations, "splats": host.len(), "sh_degree": a.sh_degree,
        "strategy": format!("{:?}", a.strategy), "seconds": fitted.seconds, "seconds_per_iteration": per_step,
        "psnr": evaluation.psnr(), "ssim": evaluation.ssim(), "depth_abs_rel": evaluation.depth_abs_rel(),
        "depth_loss": a.depth_loss, "test": evaluation.to_json(), "adapter": ctx.adapter_info().name,
    });
    write_atomically(
        &folder.claim("metrics.json")?,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    let depth_error = evaluation.depth_abs_rel();
    match evaluation.psnr() {
        Some(p) => say!(
            "{} splats after {} steps ({per_step:.3} s/step); held-out PSNR {p:.2} dB, SSIM {:.4}{} over {} views",
            host.len(),
            a.iterations,
            evaluation.ssim().unwrap_or(0.0),
            depth_error
                .map(|e| format!(", depth AbsRel {e:.4}"))
                .unwrap_or_default(),
            test.len()
        ),
        None => say!("{} splats after {} steps ({per_step:.3} s/step)", host.len(), a.iterations),
    }
    say!("outputs in {}", a.out.display());
    Ok(())
}
