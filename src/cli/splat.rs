//! `splatting-tapir splat`: trains 3D Gaussian splats from posed images
//! (a TUM RGB-D folder, a COLMAP text model, a nerfstudio transforms.json),
//! holding out every K-th frame, and writes `splats.ply`, the held-out
//! renders, `metrics.json` and a checkpoint that `--resume` continues.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use splatting_tapir::fileio::prepare_output_folder;
use splatting_tapir::fileio::{write_atomically, write_png};
use splatting_tapir::gpu::GpuContext;
use splatting_tapir::splat::loss::Target;
use splatting_tapir::splat::metrics::{depth_abs_rel, psnr, ssim, to_unit};
use splatting_tapir::splat::scene::{Scene, SceneSource};
use splatting_tapir::splat::train::{
    random_in_frusta, view_for_step, DefaultStrategy, DepthWeight, McmcStrategy, Strategy,
    TrainConfig, Trainer,
};
use splatting_tapir::splat::{checkpoint, ply, HostSplats, RenderOptions, SplatCamera};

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
    #[arg(long, default_value_t = 1)]
    downscale: usize,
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
    /// Continue from <out>/checkpoint.safetensors.
    #[arg(long)]
    resume: bool,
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
    let folder = prepare_output_folder(&a.out, Some(&a.input))?;
    run_in(ctx, a)?;
    folder.keep();
    Ok(())
}

fn run_in(ctx: &GpuContext, a: SplatArgs) -> anyhow::Result<()> {
    if a.sh_degree > 3 {
        bail!("--sh-degree {}: SH degrees go up to 3", a.sh_degree);
    }
    if a.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let source = SceneSource::detect(&a.input, a.images.as_deref())?;
    let scene = Scene::load(&source, a.downscale.max(1), a.max_points)?;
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
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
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
    let ckpt = a.out.join("checkpoint.safetensors");
    let mut trainer = if a.resume && ckpt.exists() {
        let state = checkpoint::load(&ckpt)?;
        eprintln!(
            "resuming at step {} with {} splats",
            state.step,
            state.splats.len()
        );
        Trainer::resume(ctx, &state, scene.extent, config)?
    } else {
        let init = if scene.points.is_empty() {
            let cams: Vec<SplatCamera> = train.iter().map(|&i| scene.views[i].camera).collect();
            random_in_frusta(&cams, 100_000.min(a.max_splats), scene.extent, a.seed)
        } else {
            HostSplats::from_points(&scene.points, 0)
        };
        Trainer::new(ctx, &init, scene.extent, config)?
    };
    let targets: Vec<Target> = train
        .iter()
        .map(|&i| {
            let v = &scene.views[i];
            Target::upload_with_depth(
                ctx,
                &v.image,
                v.depth.as_deref().filter(|_| a.depth_loss > 0.0),
            )
        })
        .collect::<Result<_, _>>()?;
    let bar = ProgressBar::new(a.iterations as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} (eta {eta}) {msg}")
            .expect("valid template"),
    );
    bar.set_position(trainer.steps() as u64);
    let started = Instant::now();
    let first_step = trainer.steps();
    while trainer.steps() < a.iterations {
        let t = trainer.steps();
        let k = view_for_step(a.seed, t, train.len());
        let view = &scene.views[train[k]];
        let report = (t + 1) % 100 == 0;
        let stats = trainer.step(ctx, &view.camera, &targets[k], report)?;
        if let Some(loss) = stats.loss {
            bar.set_message(format!("loss {loss:.4}, {} splats", stats.splats));
        }
        bar.set_position(stats.step as u64);
        if stats.step % a.checkpoint_every.max(1) == 0 || stats.step == a.iterations {
            checkpoint::save(&ckpt, &trainer.state(ctx)?)?;
        }
    }
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let per_step = seconds / (a.iterations - first_step).max(1) as f64;
    // Outputs.
    let host = trainer.splats().download(ctx)?;
    ply::write_ply(&a.out.join("splats.ply"), &host)?;
    let rasterizer = trainer.rasterizer(ctx);
    let renders = a.out.join("renders/test");
    std::fs::create_dir_all(&renders)?;
    let mut frames = Vec::new();
    for &i in &test {
        let v = &scene.views[i];
        let render = rasterizer.render(ctx, trainer.splats(), &v.camera)?;
        let (rgb, img) = render.image(ctx)?;
        let truth = to_unit(&v.image);
        let (p, s) = (
            psnr(&rgb, &truth),
            ssim(&rgb, &truth, img.width() as usize, img.height() as usize),
        );
        write_png(&renders.join(format!("{}.png", v.name)), &img)?;
        let mut frame = serde_json::json!({"frame": v.name, "psnr": p, "ssim": s});
        if let Some(known) = &v.depth {
            frame["depth_abs_rel"] =
                serde_json::json!(depth_abs_rel(&render.depth.to_vec(ctx)?, known));
        }
        frames.push(frame);
    }
    let mean = |key: &str| -> Option<f64> {
        (!frames.is_empty()).then(|| {
            frames
                .iter()
                .map(|f| f[key].as_f64().unwrap_or(0.0))
                .sum::<f64>()
                / frames.len() as f64
        })
    };
    let depth_errors: Vec<f64> = frames
        .iter()
        .filter_map(|f| f["depth_abs_rel"].as_f64())
        .collect();
    let depth_error = (!depth_errors.is_empty())
        .then(|| depth_errors.iter().sum::<f64>() / depth_errors.len() as f64);
    let report = serde_json::json!({
        "input": a.input, "views": scene.views.len(), "train_views": train.len(),
        "test_views": test.len(), "eval_every": a.eval_every, "width": size.width, "height": size.height,
        "iterations": a.iterations, "splats": host.len(), "sh_degree": a.sh_degree,
        "strategy": format!("{:?}", a.strategy), "seconds": seconds, "seconds_per_iteration": per_step,
        "psnr": mean("psnr"), "ssim": mean("ssim"), "depth_abs_rel": depth_error,
        "depth_loss": a.depth_loss, "test": frames, "adapter": ctx.adapter_info().name,
    });
    write_atomically(
        &a.out.join("metrics.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    match mean("psnr") {
        Some(p) => println!(
            "{} splats after {} steps ({per_step:.3} s/step); held-out PSNR {p:.2} dB, SSIM {:.4}{} over {} views",
            host.len(),
            a.iterations,
            mean("ssim").unwrap_or(0.0),
            depth_error
                .map(|e| format!(", depth AbsRel {e:.4}"))
                .unwrap_or_default(),
            test.len()
        ),
        None => println!("{} splats after {} steps ({per_step:.3} s/step)", host.len(), a.iterations),
    }
    println!("outputs in {}", a.out.display());
    Ok(())
}
