//! The depth stage: one depth map per frame, from the input's depth sensor,
//! from Depth-Anything (metric or relative), or from a folder of maps
//! (`splatting-tapir depth`'s `.npy`, or 16-bit PNGs in TUM's millimetre
//! fifths). Model maps are cached per frame (`stages/depth/<stem>.npy`),
//! so a killed run resumes at the frame it was on. Every map is checked
//! once and read again from its file when a stage needs it
//! ([`DepthStageOutput::map`]), so host memory holds one, not the video's.
//!
//! Relative maps (Depth-Anything's relative models) are affine-invariant
//! disparity, `d = a / z + b`. They are turned into depth as `1 / d` and each
//! frame scaled to a median of 1: the scale `a` is a per-frame factor that
//! SIM-Sync's Sim(3) absorbs exactly, but the shift `b` is not modelled —
//! `1 / d = z / (a + b z)` bends depth (compressing the far range when
//! `b > 0`), which no similarity undoes. GNC rejects the worst of it; the
//! paper's configuration uses a metric model.

use std::path::{Path, PathBuf};

pub mod command;
mod maps;
mod model;
pub mod triangulate;

pub use maps::{FolderDepth, SensorDepth};
pub use model::{estimate_into, MapFiles, ModelDepth};
use triangulate::TriangulatedDepth;

use super::input::RunInput;
use super::PipelineError;
use crate::geometry::depth::DepthUnit;
use crate::geometry::{Camera, DepthMap};
use crate::gpu::GpuContext;
pub use crate::lift::FrameDepth;
use crate::track::points::VisibleTracks;

/// Where the depth maps come from.
#[derive(Clone, Debug, PartialEq)]
pub enum DepthChoice {
    /// The input's depth sensor (a TUM RGB-D folder's `depth.txt`).
    Sensor,
    /// Depth-Anything from a checkpoint.
    Model {
        /// `model.safetensors` or a converted original checkpoint.
        weights: PathBuf,
        /// Hugging Face `config.json` (`None`: the one beside the weights,
        /// else inferred from the shapes with `v1` / `metric`).
        config: Option<PathBuf>,
        /// Without a config: the checkpoint is Depth-Anything V1.
        v1: bool,
        /// Without a config: a metric model with this maximum depth (metres);
        /// `None`: relative.
        metric: Option<f32>,
        /// Target side of the network input (518 as the checkpoints were trained).
        size: usize,
    },
    /// A folder of maps named by the frames' stems.
    Folder {
        /// The folder.
        dir: PathBuf,
        /// The maps are relative disparity (a relative model's `.npy`), not metres.
        relative: bool,
    },
    /// Triangulated from the tracks (structure from motion): the default
    /// without a sensor or weights.
    Triangulate,
}

/// Where each frame's depth map comes from: the seam every depth source
/// plugs into (the sensor's, a folder's, Depth-Anything's). A source names
/// itself, is checked before any work, and gives per frame a map, its unit
/// and validity (0 where it has no depth) as a [`DepthStageOutput`],
/// computing and caching in its stage folder what needs computing. It sees
/// the tracks, so a source may derive depth from them.
pub trait DepthSource {
    /// The source in words (the log, `report.json`).
    fn name(&self) -> String;

    /// Fails, saying what to do, when something it needs is missing: a run
    /// checks this before any work.
    fn check(&self) -> Result<(), PipelineError> {
        Ok(())
    }

    /// Whether the maps are a depth sensor's: exact enough that GNC's bound
    /// is absolute (1 cm) and bundle adjustment is off by default.
    fn is_sensor(&self) -> bool {
        false
    }

    /// Every frame's map of `from`, computed into or reused from `dir`.
    fn maps(
        &self,
        ctx: &GpuContext,
        from: &DepthInputs,
        dir: &Path,
        log: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError>;
}

/// What a depth source may read: the frames, and the visible tracks.
pub struct DepthInputs<'a> {
    /// The run's input.
    pub input: &'a RunInput,
    /// The tracks stage's visible observations.
    pub tracks: &'a VisibleTracks,
}

impl DepthChoice {
    /// The source this choice names.
    pub fn source(&self) -> Box<dyn DepthSource> {
        match self {
            DepthChoice::Sensor => Box::new(SensorDepth),
            DepthChoice::Triangulate => Box::new(TriangulatedDepth::default()),
            DepthChoice::Folder { dir, relative } => Box::new(FolderDepth {
                dir: dir.clone(),
                relative: *relative,
            }),
            DepthChoice::Model {
                weights,
                config,
                v1,
                metric,
                size,
            } => Box::new(ModelDepth {
                weights: weights.clone(),
                config: config.clone(),
                v1: *v1,
                metric: *metric,
                size: *size,
            }),
        }
    }

    /// The source in words.
    pub fn name(&self) -> String {
        self.source().name()
    }

    /// Fails, saying what to do, when the source is missing something.
    pub fn check(&self) -> Result<(), PipelineError> {
        self.source().check()
    }
}

/// A frame's depth map on disk.
#[derive(Clone, Debug)]
enum MapFile {
    /// `.npy` float32 (a model's cache, a folder's), in this unit.
    Npy(PathBuf, DepthUnit),
    /// 16-bit PNG at TUM's 5000 per metre (a sensor's, a folder's).
    Png(PathBuf, DepthUnit),
}

impl MapFile {
    fn read(&self) -> Result<DepthMap, PipelineError> {
        match self {
            MapFile::Npy(path, unit) => {
                let bytes =
                    std::fs::read(path).map_err(|e| err(format!("{}: {e}", path.display())))?;
                decode_map(&bytes, path, *unit)
            }
            MapFile::Png(path, unit) => {
                let mut m =
                    DepthMap::read_png(path, crate::datasets::tum::DEPTH_SCALE).map_err(err)?;
                m.unit = *unit;
                Ok(m)
            }
        }
    }

    fn path(&self) -> &Path {
        match self {
            MapFile::Npy(p, _) | MapFile::Png(p, _) => p,
        }
    }
}

/// Where the depth of each frame is.
#[derive(Clone, Debug)]
enum Maps {
    /// A dense map per frame, in its file.
    Dense(Vec<MapFile>),
    /// Per frame, the depth of some of its visible observations:
    /// `(index among the frame's observations, depth)`, ascending.
    Observations(Vec<Vec<(usize, f64)>>),
}

/// What the depth stage hands on: where each frame's map is, checked.
#[derive(Clone, Debug)]
pub struct DepthStageOutput {
    maps: Maps,
    /// Whether the maps are relative (then each frame's scale is free).
    pub relative: bool,
    /// The lifting's default maximum depth for this source.
    pub max_depth: f64,
    /// Whether the maps came from the cache (model) or needed no compute.
    pub reused: bool,
    /// What the source reports for `report.json` (a triangulation's summary).
    pub report: Option<serde_json::Value>,
    /// The camera the depth is in when the source refined the guessed
    /// intrinsics (a triangulation's focal length); every later stage
    /// uses it instead of the input's.
    pub camera: Option<Camera>,
}

impl DepthStageOutput {
    /// Frame `i`'s map, read from its file: in metres, or for relative
    /// sources in units of the frame's median depth (see the module notes).
    /// Fails for a source with depth at the observations only
    /// ([`DepthStageOutput::is_dense`]).
    pub fn map(&self, i: usize) -> Result<DepthMap, PipelineError> {
        let Maps::Dense(files) = &self.maps else {
            return Err(err(format!(
                "frame {i}: the depth was triangulated at the track points; there is no dense map"
            )));
        };
        let mut m = files[i].read()?;
        if self.relative {
            to_median_depth(&mut m);
        }
        Ok(m)
    }

    /// Frame `i`'s depth as lifting reads it: its map, or the depth of its
    /// observations.
    pub fn frame(&self, i: usize) -> Result<FrameDepth<'_>, PipelineError> {
        match &self.maps {
            Maps::Dense(_) => Ok(FrameDepth::Map(std::borrow::Cow::Owned(self.map(i)?))),
            Maps::Observations(o) => Ok(FrameDepth::Observations(&o[i])),
        }
    }

    /// Whether every frame has a dense map (sensor, model, folder); false
    /// for depth triangulated at the track points.
    pub fn is_dense(&self) -> bool {
        matches!(self.maps, Maps::Dense(_))
    }

    /// The depth of the observations, from a source that has depth there
    /// only (see [`FrameDepth::Observations`]).
    pub fn at_observations(
        observations: Vec<Vec<(usize, f64)>>,
        max_depth: f64,
        reused: bool,
        report: Option<serde_json::Value>,
        camera: Option<Camera>,
    ) -> Self {
        DepthStageOutput {
            maps: Maps::Observations(observations),
            relative: false,
            max_depth,
            reused,
            report,
            camera,
        }
    }

    /// Frames.
    pub fn len(&self) -> usize {
        match &self.maps {
            Maps::Dense(f) => f.len(),
            Maps::Observations(o) => o.len(),
        }
    }

    /// Never true (an input has at least two frames).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn err(msg: impl std::fmt::Display) -> PipelineError {
    PipelineError {
        stage: "depth",
        msg: msg.to_string(),
    }
}

/// Runs (or reuses) the depth stage of `input` in `dir`: `choice`'s source
/// over every frame.
pub fn depth_stage(
    ctx: &GpuContext,
    from: &DepthInputs,
    choice: &DepthChoice,
    dir: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<DepthStageOutput, PipelineError> {
    choice.source().maps(ctx, from, dir, log)
}

/// Refuses a map whose size is not the frames'.
fn check_size(map: &DepthMap, what: &Path, input: &RunInput) -> Result<(), PipelineError> {
    let (w, h) = input.size();
    let (w, h) = (w as usize, h as usize);
    if (map.width, map.height) != (w, h) {
        return Err(err(format!(
            "{}: a {}x{} map for {w}x{h} frames; depth maps must have the frames' size",
            what.display(),
            map.width,
            map.height
        )));
    }
    Ok(())
}

/// A `.npy` depth map (`H x W` or `1 x H x W` float32).
fn decode_map(bytes: &[u8], path: &Path, unit: DepthUnit) -> Result<DepthMap, PipelineError> {
    let (shape, data) =
        crate::npy::decode_f32(bytes).map_err(|e| err(format!("{}: {e}", path.display())))?;
    match shape[..] {
        [h, w] | [1, h, w] => Ok(DepthMap {
            width: w,
            height: h,
            data,
            unit,
        }),
        _ => Err(err(format!(
            "{}: shape {shape:?}; a depth map is H x W float32",
            path.display()
        ))),
    }
}

/// A relative map (disparity) as depth with a median of 1 (see the module
/// notes).
fn to_median_depth(m: &mut DepthMap) {
    for v in &mut m.data {
        *v = if v.is_finite() && *v > 0.0 {
            1.0 / *v
        } else {
            0.0
        };
    }
    let mut valid: Vec<f32> = m.data.iter().copied().filter(|&v| v > 0.0).collect();
    if !valid.is_empty() {
        let k = valid.len() / 2;
        let median = *valid.select_nth_unstable_by(k, f32::total_cmp).1;
        for v in &mut m.data {
            *v /= median;
        }
    }
    m.unit = DepthUnit::Metres;
}

/// The stage's output: relative maps are turned into depth as they are
/// read ([`DepthStageOutput::map`]); metric maps pass as they are.
fn finish(files: Vec<MapFile>, relative: bool, max_depth: f64, reused: bool) -> DepthStageOutput {
    DepthStageOutput {
        maps: Maps::Dense(files),
        relative,
        // Ten times a frame's median depth bounds a relative map.
        max_depth: if relative { 10.0 } else { max_depth },
        reused,
        report: None,
        camera: None,
    }
}

/// The depth source a run uses when none is named: the sensor's where the
/// input has one, else the model when weights are given, else depth
/// triangulated from the tracks.
pub fn default_choice(input: &RunInput, weights: Option<&Path>) -> DepthChoice {
    if input.has_sensor_depth() {
        DepthChoice::Sensor
    } else {
        weights.map_or(DepthChoice::Triangulate, |w| DepthChoice::Model {
            weights: w.to_path_buf(),
            config: None,
            v1: false,
            metric: None,
            size: 518,
        })
    }
}
