//! `splatting-tapir run`: the method end to end on a video, a folder of
//! frames, a TUM RGB-D folder or a KITTI sequence (tracks, depth, lifting,
//! SIM-Sync, splats), and `splatting-tapir demo`: the same, weight-free, on
//! a synthetic room rendered first.

use std::path::PathBuf;

use splatting_tapir::gpu::GpuContext;
use splatting_tapir::pipeline::demo::demo as run_demo;
use splatting_tapir::pipeline::depth::DepthChoice;
use splatting_tapir::pipeline::input::{InputOptions, Intrinsics};
use splatting_tapir::pipeline::poses::PoseOptions;
use splatting_tapir::pipeline::run::{run as run_pipeline, RunOptions, Until};
use splatting_tapir::pipeline::splats::SplatOptions;
use splatting_tapir::pipeline::tracks::{TrackStageOptions, TrackerChoice};
use splatting_tapir::track::klt::anchor::AnchorOptions;
use splatting_tapir::track::TapirVariant;

/// The trackers, as the command line names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TrackerArg {
    /// TAPIR or BootsTAPIR from --track-weights (told apart by the tensor shapes).
    Tapir,
    /// BootsTAPIR from --track-weights (refused if the file is TAPIR).
    Bootstapir,
    /// Pyramidal Lucas-Kanade on Shi-Tomasi corners; no weights.
    Klt,
    /// SIFT features matched between frame pairs (photos taken around a scene,
    /// which no tracker follows from shot to shot); no weights.
    Sift,
}

/// Options of the `run` command.
#[derive(clap::Args)]
pub struct RunArgs {
    /// A video (needs ffmpeg), a folder of frames, a TUM RGB-D folder (rgb.txt; depth.txt
    /// and calibration.txt if present) or a KITTI sequence (sequences/NN). A groundtruth.txt
    /// (KITTI: poses/NN.txt) is used only for the report.
    input: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// The tracker (default: tapir with --track-weights, else klt).
    #[arg(long, value_enum)]
    tracker: Option<TrackerArg>,
    /// TAPIR / BootsTAPIR checkpoint converted to safetensors (weights/README.md).
    #[arg(long)]
    track_weights: Option<PathBuf>,
    /// The depth: `sensor` (a TUM folder's depth maps), `model` (Depth-Anything from
    /// --depth-weights), `triangulate` (structure from motion on the tracks: no weights,
    /// no sensor, scale free), or a folder of maps named by the frames (<stem>.npy as
    /// `splatting-tapir depth` writes, or 16-bit <stem>.png in TUM's 5000 per metre).
    /// Default: sensor where the input has one, else model with --depth-weights, else
    /// triangulate.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Depth-Anything checkpoint (weights/README.md); its config.json is read from beside it.
    #[arg(long)]
    depth_weights: Option<PathBuf>,
    /// Without a config.json beside --depth-weights: a metric model with this maximum
    /// depth in metres (V2 Metric-Indoor 20, Metric-Outdoor 80); without it, relative.
    #[arg(long)]
    depth_metric: Option<f32>,
    /// Without a config.json: the checkpoint is Depth-Anything V1.
    #[arg(long)]
    depth_v1: bool,
    /// Target side of Depth-Anything's input.
    #[arg(long, default_value_t = 518)]
    depth_size: usize,
    /// A --depth folder holds a relative model's disparity, not metres.
    #[arg(long)]
    depth_relative: bool,
    /// Intrinsics fx,fy,cx,cy[,k1,k2,p1,p2[,k3]] in pixels of the frames (default: the
    /// dataset's; for a video or frames, guessed with a warning).
    #[arg(long, allow_hyphen_values = true)]
    intrinsics: Option<String>,
    /// Frame rate of a folder of frames, for the trajectory's timestamps.
    #[arg(long, default_value_t = 30.0, value_parser = positive, allow_hyphen_values = true)]
    fps: f64,
    /// Query points per chunk of frames (5,000 as the paper).
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u32).range(1..))]
    points: u32,
    /// Frames per tracking chunk (50 as the paper's TAPIR-50; at least 2).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(2..))]
    chunk: u32,
    /// Frames a chunk shares with the next; tracks visible on the next chunk's first
    /// frame are queried again there, which links them.
    #[arg(long, default_value_t = 5)]
    chunk_overlap: usize,
    /// Fresh queries on frames of a chunk at most this many apart (its first and last
    /// frames included).
    #[arg(long, default_value_t = 20)]
    query_every: usize,
    /// Seed of TAPIR's random query points.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames whose longer side exceeds this many pixels are tracked downscaled to it
    /// (the tracks are scaled back: the camera, depth and splats keep the frames' size);
    /// 0 tracks at the frames' size.
    #[arg(long, default_value_t = splatting_tapir::pipeline::tracks::MAX_SIDE)]
    track_max_side: u32,
    /// KLT's drift correction: every observation re-aligned against its query frame
    /// (an affine warp with gain and bias), ending tracks no warp explains; false
    /// tracks as OpenCV's calcOpticalFlowPyrLK alone.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    klt_anchor: bool,
    /// Loop linking after the first pose solve: each track looked for, from its
    /// predicted position, in the posed frames far from its own that face it, and the
    /// poses solved again with what is found. Default: where the poses are
    /// bundle-adjusted (every depth but a sensor's, unless --refine says otherwise).
    #[arg(long, action = clap::ArgAction::Set)]
    link_loops: Option<bool>,
    /// Where consecutive frames share fewer than 30 tracks (a jump the tracker did not
    /// follow: frames sampled with gaps, a cut), SIFT is matched across the gap and its
    /// tracks added (false: the tracker's tracks alone).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    bridge_gaps: bool,
    /// A folder of frames of slightly different sizes (within 10 %, as photos
    /// undistorted one by one are) is cut to the size they share, each frame about its
    /// centre (default: refused).
    #[arg(long)]
    crop_to_common: bool,
    /// With --tracker sift: each frame matched with the frames at most this far
    /// from it in file order (default: every pair, as COLMAP's exhaustive matching).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    match_window: Option<u64>,
    /// Last stage to run.
    #[arg(long, value_enum, default_value_t = Until::Splats)]
    until: Until,
    /// Train splats on the frames downscaled this many times per side (default: as
    /// needed to bring the longer side to 1600 px or below).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    splat_downscale: Option<u32>,
    /// Splat training steps.
    #[arg(long, default_value_t = 7000, value_parser = clap::value_parser!(u32).range(1..))]
    iterations: u32,
    /// At most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Use a damaged video's frames up to the damage instead of refusing it.
    #[arg(long)]
    truncated_ok: bool,
    /// Skip the fly-through video.
    #[arg(long)]
    no_video: bool,
    /// Splat training steps between checkpoints (a killed run resumes from the last).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u32).range(1..))]
    checkpoint_every: u32,
    /// Weight of the splat trainer's depth term on the frames' depth maps, decaying
    /// log-linearly to a hundredth of it (INRIA's depth regularisation); 0 turns it off.
    #[arg(long, default_value_t = 1.0, value_parser = super::splat::parse_weight)]
    depth_loss: f32,
    /// SIM-Sync's view graph: partners per frame (0: every pair sharing enough tracks).
    #[arg(long, default_value_t = 16)]
    neighbours: usize,
    /// GNC's noise bound, the largest residual of an inlier in the depth's units, fixed
    /// (default: estimated from the run's own residuals, at most 1 cm for sensor depth and
    /// 3 % of the median depth otherwise).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    noise_bound: Option<f64>,
    /// Bundle-adjust SIM-Sync's poses on the tracks' reprojection error: on or off
    /// (default: on unless the depth is a sensor's).
    #[arg(long)]
    refine: Option<bool>,
    /// Lifting drops points deeper than this (default: 10 m for sensor depth, 95 % of a
    /// metric model's range, 10 median depths for relative depth, 20 for a folder).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    max_depth: Option<f64>,
    /// Write into a non-empty folder that `run` did not make (files of the same name are
    /// replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Parses a finite number above 0.
pub fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("'{s}': expected a finite number above 0")),
    }
}

impl RunArgs {
    fn options(&self) -> anyhow::Result<RunOptions> {
        if self.chunk_overlap >= self.chunk as usize {
            anyhow::bail!(
                "--chunk-overlap {} must be below --chunk {}: chunks would not advance",
                self.chunk_overlap,
                self.chunk
            );
        }
        let tracker = match (self.tracker, &self.track_weights) {
            (Some(TrackerArg::Klt), _) | (None, None) => TrackerChoice::Klt,
            (Some(TrackerArg::Sift), _) => TrackerChoice::Sift,
            (Some(t), Some(w)) => TrackerChoice::Tapir {
                weights: w.clone(),
                variant: (t == TrackerArg::Bootstapir).then_some(TapirVariant::BootsTapir),
            },
            (None, Some(w)) => TrackerChoice::Tapir {
                weights: w.clone(),
                variant: None,
            },
            (Some(t), None) => anyhow::bail!(
                "--tracker {} needs --track-weights (where to get them: weights/README.md); \
                 --tracker klt needs none",
                format!("{t:?}").to_lowercase()
            ),
        };
        // A path, so a folder whose name is not UTF-8 is taken as it is.
        let depth = match self.depth.as_deref().map(|p| (p, p.to_str())) {
            Some((_, Some("sensor"))) => Some(DepthChoice::Sensor),
            Some((_, Some("triangulate"))) => Some(DepthChoice::Triangulate),
            Some((_, Some("model"))) => Some(DepthChoice::Model {
                weights: self.depth_weights.clone().ok_or_else(|| {
                    anyhow::anyhow!(
                        "--depth model needs --depth-weights (Depth-Anything checkpoints: \
                         weights/README.md)"
                    )
                })?,
                config: None,
                v1: self.depth_v1,
                metric: self.depth_metric,
                size: self.depth_size,
            }),
            Some((folder, _)) => {
                let dir = folder.to_path_buf();
                if !dir.is_dir() {
                    anyhow::bail!(
                        "--depth {}: not `sensor`, `model`, `triangulate`, or a folder of depth maps",
                        folder.display()
                    );
                }
                Some(DepthChoice::Folder {
                    dir,
                    relative: self.depth_relative,
                })
            }
            None => self
                .depth_weights
                .clone()
                .map(|weights| DepthChoice::Model {
                    weights,
                    config: None,
                    v1: self.depth_v1,
                    metric: self.depth_metric,
                    size: self.depth_size,
                }),
        };
        let intrinsics = self
            .intrinsics
            .as_deref()
            .map(|s| {
                s.parse::<Intrinsics>()
                    .map_err(|e| anyhow::anyhow!("--intrinsics {s}: {e}"))
            })
            .transpose()?;
        Ok(RunOptions {
            input: InputOptions {
                max_frames: self.max_frames,
                intrinsics,
                fps: self.fps,
                truncated_ok: self.truncated_ok,
                crop_to_common: self.crop_to_common,
            },
            tracks: TrackStageOptions {
                tracker,
                points: self.points as usize,
                query_every: self.query_every,
                chunk: self.chunk as usize,
                overlap: self.chunk_overlap,
                seed: self.seed,
                max_side: (self.track_max_side > 0).then_some(self.track_max_side),
                match_window: self.match_window.map(|w| w as usize),
                bridge_gaps: self.bridge_gaps,
                anchor: self.klt_anchor.then(AnchorOptions::default),
            },
            depth,
            poses: PoseOptions {
                max_depth: self.max_depth,
                refine: self.refine,
                neighbours: (self.neighbours > 0).then_some(self.neighbours),
                noise_bound: self.noise_bound,
                link: self.link_loops,
                ..PoseOptions::default()
            },
            splats: SplatOptions {
                iterations: self.iterations as usize,
                depth_loss: self.depth_loss,
                seed: self.seed,
                checkpoint_every: self.checkpoint_every as usize,
                downscale: self.splat_downscale.map(|d| d as usize),
                ..SplatOptions::default()
            },
            until: self.until,
            video: !self.no_video,
            overwrite: self.overwrite,
        })
    }
}

pub fn run(ctx: &GpuContext, a: RunArgs) -> anyhow::Result<()> {
    let options = a.options()?;
    let report = run_pipeline(ctx, &a.input, &a.out, &options, &mut |line| {
        eprintln!("{line}")
    })?;
    say!("{}", report.summary(&a.out));
    Ok(())
}

/// Options of the `demo` command.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "demo")]
    out: PathBuf,
    /// Write into a non-empty folder that `demo` did not make (files of the
    /// same name are replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Runs the `demo` command: a synthetic textured room with known poses and
/// exact depth, through the whole weight-free pipeline.
pub fn demo(ctx: &GpuContext, a: DemoArgs) -> anyhow::Result<()> {
    let done = run_demo(ctx, &a.out, a.overwrite, &mut |line| eprintln!("{line}"))?;
    let ((results, report), (without, bare)) = (done.with_depth, done.without_depth);
    say!("{}", report.summary(&results));
    say!("\nwithout the depth (triangulated from the tracks):");
    say!("{}", bare.summary(&without));
    Ok(())
}
