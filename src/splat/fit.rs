//! The one training loop behind every front end (`splat`, `run`, `demo`):
//! [`fit`] drives a [`Trainer`] over a scene's training views, saving keyed
//! checkpoints it resumes from, and reports each step to a callback that the
//! command line only prints; [`evaluate`] renders the held-out views and
//! scores them.

use std::path::PathBuf;
use std::time::Instant;

use image::RgbImage;

use super::loss::Target;
use super::metrics::{depth_abs_rel, psnr, ssim, to_unit};
use super::scene::Scene;
use super::train::{view_for_step, StepStats, TrainConfig, Trainer};
use super::{checkpoint, HostSplats, Rasterizer, Splats};
use crate::fileio::FileError;
use crate::gpu::{GpuContext, GpuError};
use crate::seeded::fnv1a_bytes;

/// Training failed.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// A kernel or buffer failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// The checkpoint asked for cannot be resumed (another scene or
    /// options, or already past the steps asked for); the message says what
    /// to do.
    #[error("{0}")]
    Resume(String),
}

/// When a checkpoint of another run is found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resume {
    /// Start from the initial splats and overwrite it (the pipeline's
    /// stage folder: every checkpoint there is the pipeline's own).
    Restart,
    /// Refuse, naming the file (`splat --resume`: the user asked to continue
    /// that run, and another scene's splats would be trained on this one).
    Refuse,
}

/// Where and how often a run saves its state.
#[derive(Clone, Debug)]
pub struct Checkpoints {
    /// The checkpoint file.
    pub path: PathBuf,
    /// Steps between saves (the last step is always saved).
    pub every: usize,
    /// What the run trains on and with ([`run_key`]): a checkpoint with
    /// another key is not resumed.
    pub key: String,
    /// What a checkpoint with another key makes the run do.
    pub on_other: Resume,
}

/// The key of a training run: a hash of the views (names, cameras,
/// pixels, depth), the training split, the initial points and every
/// option except the step count (a run may be resumed to more steps).
pub fn run_key(scene: &Scene, train: &[usize], config: &TrainConfig) -> String {
    let mut bytes = Vec::new();
    for &i in train {
        let v = &scene.views[i];
        bytes.extend_from_slice(v.name.as_bytes());
        bytes.extend_from_slice(format!("{:?}", v.camera).as_bytes());
        bytes.extend_from_slice(&fnv1a_bytes(v.image.as_raw()).to_le_bytes());
        if let Some(d) = &v.depth {
            bytes.extend_from_slice(&fnv1a_bytes(bytemuck::cast_slice(d)).to_le_bytes());
        }
    }
    for (p, c) in &scene.points {
        bytes.extend_from_slice(format!("{p:?}{c:?}").as_bytes());
    }
    let options = TrainConfig {
        iterations: 0,
        ..*config
    };
    bytes.extend_from_slice(format!("{options:?}").as_bytes());
    format!("{:016x}", fnv1a_bytes(&bytes))
}

/// What [`fit`] reports as it goes.
#[derive(Clone, Copy, Debug)]
pub enum FitEvent {
    /// Continuing from a checkpoint at this step with this many splats.
    Resumed {
        /// Steps the checkpoint had taken.
        step: usize,
        /// Its splats.
        splats: usize,
    },
    /// A step was taken.
    Step(StepStats),
    /// The state after this step was saved.
    Saved {
        /// The step.
        step: usize,
    },
}

/// A finished training run.
pub struct Fitted {
    /// The trainer after the last step.
    pub trainer: Trainer,
    /// The step it started from (0, or a resumed checkpoint's).
    pub first_step: usize,
    /// Seconds spent stepping in this process.
    pub seconds: f64,
}

impl Fitted {
    /// Seconds per step taken in this process.
    pub fn seconds_per_step(&self) -> f64 {
        self.seconds / (self.trainer.steps() - self.first_step).max(1) as f64
    }
}

/// How [`fit`] trains.
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// The trainer's configuration (its `iterations` are the last step).
    pub config: TrainConfig,
    /// Where the state is saved and resumed from (`None`: never).
    pub checkpoints: Option<Checkpoints>,
    /// Steps between loss read-backs, which cost a GPU sync (0: never).
    pub report_every: usize,
}

/// Trains splats on `scene`'s views `train` for `config.iterations` steps,
/// from `init` or from the checkpoint file when it holds this run's state;
/// the view of each step is [`view_for_step`] of `config.seed`. Views'
/// depth maps feed the depth term only when its weight is on. `progress`
/// sees every step.
pub fn fit(
    ctx: &GpuContext,
    scene: &Scene,
    train: &[usize],
    init: &dyn Fn() -> HostSplats,
    options: &FitOptions,
    progress: &mut dyn FnMut(FitEvent),
) -> Result<Fitted, FitError> {
    let (config, report_every) = (options.config, options.report_every);
    let checkpoints = options.checkpoints.as_ref();
    let mut trainer = match checkpoints.and_then(|c| c.path.exists().then_some(c)) {
        Some(c) => {
            let (step, key) = checkpoint::peek(&c.path)?;
            let same = key.as_deref() == Some(c.key.as_str());
            match (same, c.on_other) {
                (true, _) if step > config.iterations => {
                    return Err(FitError::Resume(format!(
                        "{}: the checkpoint is at step {step}, past the {} steps asked for: give \
                         --iterations above {step}, or delete it to train from the start",
                        c.path.display(),
                        config.iterations
                    )));
                }
                (true, _) => {
                    let state = checkpoint::load(&c.path)?;
                    progress(FitEvent::Resumed {
                        step: state.step,
                        splats: state.splats.len(),
                    });
                    Trainer::resume(ctx, &state, scene.extent, config)?
                }
                (false, Resume::Refuse) => {
                    return Err(FitError::Resume(format!(
                        "{}: the checkpoint (step {step}) was written by a run on other views or \
                         with other options ({}): leave out --resume to start over, or give the \
                         input and options it was trained with",
                        c.path.display(),
                        match key {
                            Some(k) => format!("its key {k}, this run's {}", c.key),
                            None => "it has no key".to_string(),
                        }
                    )));
                }
                (false, Resume::Restart) => Trainer::new(ctx, &init(), scene.extent, config)?,
            }
        }
        None => Trainer::new(ctx, &init(), scene.extent, config)?,
    };
    let with_depth = config.depth_weight.init > 0.0;
    let targets: Vec<Target> = train
        .iter()
        .map(|&i| {
            let v = &scene.views[i];
            Target::upload_with_depth(ctx, &v.image, v.depth.as_deref().filter(|_| with_depth))
        })
        .collect::<Result<_, _>>()?;
    let first_step = trainer.steps();
    let started = Instant::now();
    while trainer.steps() < config.iterations {
        let t = trainer.steps();
        let k = view_for_step(config.seed, t, train.len());
        let report = report_every > 0 && (t + 1) % report_every == 0;
        let mut stats = trainer.step(ctx, &scene.views[train[k]].camera, &targets[k], report)?;
        stats.splats = trainer.refine(ctx)?;
        progress(FitEvent::Step(stats));
        if let Some(c) = checkpoints {
            if stats.step % c.every.max(1) == 0 || stats.step == config.iterations {
                checkpoint::save_keyed(&c.path, &trainer.state(ctx)?, Some(&c.key))?;
                progress(FitEvent::Saved { step: stats.step });
            }
        }
    }
    Ok(Fitted {
        trainer,
        first_step,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// One held-out view, scored.
#[derive(Clone, Debug)]
pub struct HeldOut {
    /// The view's name.
    pub name: String,
    /// PSNR against its image, dB.
    pub psnr: f64,
    /// SSIM against its image.
    pub ssim: f64,
    /// The rendered depth's AbsRel against the view's depth map, when it has one.
    pub depth_abs_rel: Option<f64>,
}

/// Held-out views, scored.
#[derive(Clone, Debug, Default)]
pub struct Evaluation {
    /// Per view, in the order given.
    pub views: Vec<HeldOut>,
}

impl Evaluation {
    fn mean(&self, f: impl Fn(&HeldOut) -> Option<f64>) -> Option<f64> {
        let v: Vec<f64> = self.views.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// Mean PSNR (`None` without held-out views).
    pub fn psnr(&self) -> Option<f64> {
        self.mean(|v| Some(v.psnr))
    }

    /// Mean SSIM.
    pub fn ssim(&self) -> Option<f64> {
        self.mean(|v| Some(v.ssim))
    }

    /// Mean depth AbsRel over the views with a depth map.
    pub fn depth_abs_rel(&self) -> Option<f64> {
        self.mean(|v| v.depth_abs_rel)
    }

    /// Per view as JSON (`metrics.json`'s `test`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::Value::Array(
            self.views
                .iter()
                .map(|v| {
                    let mut j =
                        serde_json::json!({"frame": v.name, "psnr": v.psnr, "ssim": v.ssim});
                    if let Some(d) = v.depth_abs_rel {
                        j["depth_abs_rel"] = serde_json::json!(d);
                    }
                    j
                })
                .collect(),
        )
    }
}

/// Renders `scene`'s views `test` with `rasterizer` and scores them
/// against their images; `each` gets every view's render (to write it)
/// before the next is drawn.
pub fn evaluate(
    ctx: &GpuContext,
    rasterizer: &Rasterizer,
    splats: &Splats,
    scene: &Scene,
    test: &[usize],
    each: &mut dyn FnMut(&HeldOut, &RgbImage) -> Result<(), FileError>,
) -> Result<Evaluation, FitError> {
    let mut out = Evaluation::default();
    for &i in test {
        let v = &scene.views[i];
        let render = rasterizer.render(ctx, splats, &v.camera)?;
        let (rgb, img) = render.image(ctx)?;
        let truth = to_unit(&v.image);
        let depth_abs_rel = match &v.depth {
            Some(known) => depth_abs_rel(&render.depth.to_vec(ctx)?, known),
            None => None,
        };
        let scored = HeldOut {
            name: v.name.clone(),
            psnr: psnr(&rgb, &truth),
            ssim: ssim(&rgb, &truth, img.width() as usize, img.height() as usize),
            depth_abs_rel,
        };
        each(&scored, &img)?;
        out.views.push(scored);
    }
    Ok(out)
}
