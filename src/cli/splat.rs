//! `splatting-tapir splat`: trains 3D Gaussian splats from posed images
//! (a TUM RGB-D folder, a COLMAP model (text or binary), a nerfstudio transforms.json),
//! holding out every K-th frame, and writes `splats.ply`, the held-out
//! renders, `metrics.json` and a checkpoint that `--resume` continues.

use std::path::PathBuf;

use super::progress::StepProgress;
use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::scene::{train_scene, SceneEvent, SceneOptions};
use splatting_tapir::splat::train::{DefaultStrategy, McmcStrategy, Strategy};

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
    /// A TUM RGB-D folder, a COLMAP model folder (text or binary), or a transforms.json.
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
    let options = SceneOptions {
        images: a.images.clone(),
        iterations: a.iterations,
        downscale: a.downscale as usize,
        skip_missing_images: a.skip_missing_images,
        sh_degree: a.sh_degree,
        strategy: match a.strategy {
            StrategyArg::Default => Strategy::Default(DefaultStrategy::default()),
            StrategyArg::Mcmc => Strategy::Mcmc(McmcStrategy {
                cap: a.max_splats,
                ..McmcStrategy::default()
            }),
        },
        eval_every: a.eval_every,
        seed: a.seed,
        background: a.background,
        antialiased: a.antialiased,
        max_points: a.max_points,
        random_points: 100_000.min(a.max_splats),
        depth_loss: a.depth_loss,
        resume: a.resume,
        checkpoint_every: a.checkpoint_every,
    };
    let mut bar = StepProgress::new(a.iterations);
    let result = train_scene(ctx, &a.input, &options, &mut folder, &mut |e| match e {
        SceneEvent::Loaded(what) => eprintln!("{what}"),
        SceneEvent::Fit(e) => bar.event(e),
    })?;
    bar.finish();
    folder.finish()?;
    let (splats, steps, per_step) = (result.splats, a.iterations, result.seconds_per_step);
    match result.quality {
        Some((p, s)) => say!(
            "{splats} splats after {steps} steps ({per_step:.3} s/step); held-out PSNR {p:.2} dB, SSIM {s:.4}{} over {} views",
            result
                .depth_abs_rel
                .map(|e| format!(", depth AbsRel {e:.4}"))
                .unwrap_or_default(),
            result.test_views
        ),
        None => say!("{splats} splats after {steps} steps ({per_step:.3} s/step)"),
    }
    say!("outputs in {}", a.out.display());
    Ok(())
}
