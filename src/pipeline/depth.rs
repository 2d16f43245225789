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

use super::input::RunInput;
use super::PipelineError;
use super::{file_identity, StageCache};
use crate::depth::{output, ConfigSource, DepthEstimator, DepthKind, Version};
use crate::geometry::depth::DepthUnit;
use crate::geometry::DepthMap;
use crate::gpu::GpuContext;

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
}

impl DepthChoice {
    /// The source in words.
    pub fn name(&self) -> String {
        match self {
            DepthChoice::Sensor => "the sensor's".into(),
            DepthChoice::Model { weights, .. } => {
                format!("Depth-Anything from {}", weights.display())
            }
            DepthChoice::Folder { dir, relative } => format!(
                "{} maps from {}",
                if *relative { "relative" } else { "metric" },
                dir.display()
            ),
        }
    }
}

impl DepthChoice {
    /// Fails, saying where to get them, when the model's weights are
    /// missing: a run checks this before any work.
    pub fn check(&self) -> Result<(), PipelineError> {
        match self {
            DepthChoice::Model { weights, .. } if !weights.is_file() => Err(err(format!(
                "--depth-weights {}: no such file. Depth-Anything checkpoints (V1, V2, V2 \
                 Metric) and where to get them: weights/README.md",
                weights.display()
            ))),
            _ => Ok(()),
        }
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

/// What the depth stage hands on: where each frame's map is, checked.
#[derive(Clone, Debug)]
pub struct DepthStageOutput {
    files: Vec<MapFile>,
    /// Whether the maps are relative (then each frame's scale is free).
    pub relative: bool,
    /// The lifting's default maximum depth for this source.
    pub max_depth: f64,
    /// Whether the maps came from the cache (model) or needed no compute.
    pub reused: bool,
}

impl DepthStageOutput {
    /// Frame `i`'s map, read from its file: in metres, or for relative
    /// sources in units of the frame's median depth (see the module notes).
    pub fn map(&self, i: usize) -> Result<DepthMap, PipelineError> {
        let mut m = self.files[i].read()?;
        if self.relative {
            to_median_depth(&mut m);
        }
        Ok(m)
    }

    /// Frames.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Never true (an input has at least two frames).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

fn err(msg: impl std::fmt::Display) -> PipelineError {
    PipelineError {
        stage: "depth",
        msg: msg.to_string(),
    }
}

/// Runs (or reuses) the depth stage of `input` in `dir`.
pub fn depth_stage(
    ctx: &GpuContext,
    input: &RunInput,
    choice: &DepthChoice,
    dir: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<DepthStageOutput, PipelineError> {
    let (w, h) = input.size();
    let (w, h) = (w as usize, h as usize);
    let check = |map: &DepthMap, what: &Path| {
        if (map.width, map.height) != (w, h) {
            return Err(err(format!(
                "{}: a {}x{} map for {w}x{h} frames; depth maps must have the frames' size",
                what.display(),
                map.width,
                map.height
            )));
        }
        Ok(())
    };
    match choice {
        DepthChoice::Sensor => {
            if !input.has_sensor_depth() {
                return Err(err(format!(
                    "--depth sensor: {} ({}) has no depth maps (a TUM RGB-D folder's depth.txt); \
                     give --depth model --depth-weights <Depth-Anything checkpoint> or \
                     --depth <folder of .npy maps>",
                    input.root.display(),
                    input.kind.name()
                )));
            }
            let mut files = Vec::with_capacity(input.len());
            for i in 0..input.len() {
                let path = input.sensor_depth_file(i).ok_or_else(|| {
                    err(format!(
                        "frame {i} ({}) has no associated depth map in depth.txt",
                        input.stems[i]
                    ))
                })?;
                let file = MapFile::Png(path.to_path_buf(), DepthUnit::Metres);
                check(&file.read()?, file.path())?;
                files.push(file);
            }
            Ok(DepthStageOutput {
                files,
                relative: false,
                max_depth: 10.0,
                reused: true,
            })
        }
        DepthChoice::Folder {
            dir: folder,
            relative,
        } => {
            let unit = if *relative {
                DepthUnit::Relative
            } else {
                DepthUnit::Metres
            };
            let mut files = Vec::with_capacity(input.len());
            for stem in &input.stems {
                let npy = folder.join(format!("{stem}.npy"));
                let png = folder.join(format!("{stem}.png"));
                let file = if npy.is_file() {
                    MapFile::Npy(npy, unit)
                } else if png.is_file() {
                    MapFile::Png(png, unit)
                } else {
                    return Err(err(format!(
                        "no depth map for frame {stem} in {}: expected {stem}.npy (as \
                         `splatting-tapir depth` writes) or {stem}.png (16-bit, TUM's 5000 per metre)",
                        folder.display()
                    )));
                };
                check(&file.read()?, file.path())?;
                files.push(file);
            }
            Ok(finish(files, *relative, 20.0, true))
        }
        DepthChoice::Model {
            weights,
            config,
            v1,
            metric,
            size,
        } => {
            choice.check()?;
            let key = serde_json::json!({
                "frames_fnv1a": input.frames_hash, "weights": file_identity(weights),
                "config": config.as_deref().map(file_identity), "v1": v1, "metric": metric,
                "size": size, "version": 1,
            });
            let mut cache = StageCache::open(dir, "depth", &key).map_err(err)?;
            let mut model: Option<DepthEstimator> = None;
            let (mut files, mut reused) = (Vec::with_capacity(input.len()), true);
            for (i, stem) in input.stems.iter().enumerate() {
                let name = format!("{stem}.npy");
                let hit = cache
                    .read(&name)
                    .and_then(|b| decode_map(&b, &cache.path(&name), DepthUnit::Metres).ok());
                match hit {
                    Some(m) => check(&m, &cache.path(&name))?,
                    None => {
                        reused = false;
                        if model.is_none() {
                            let source = match config {
                                Some(p) => ConfigSource::HfJson(p),
                                None => ConfigSource::Infer(
                                    if *v1 { Version::V1 } else { Version::V2 },
                                    match metric {
                                        Some(m) => DepthKind::Metric { max_depth: *m },
                                        None => DepthKind::Relative,
                                    },
                                ),
                            };
                            let mut m = DepthEstimator::load(ctx, weights, source).map_err(err)?;
                            m.preprocess.target = *size;
                            model = Some(m);
                        }
                        let m = model
                            .as_ref()
                            .expect("loaded above")
                            .predict(ctx, &input.frame(i)?)
                            .map_err(err)?;
                        cache.write(&name, &output::encode_npy(&m)).map_err(err)?;
                        log(&format!("depth: frame {}/{} ({stem})", i + 1, input.len()));
                    }
                }
                files.push(MapFile::Npy(cache.path(&name), DepthUnit::Metres));
            }
            // The checkpoint's kind (a config.json decides it when there is
            // one) is recorded beside the maps for runs that load no model.
            let kind = match &model {
                Some(m) => {
                    let kind = m.model().config().kind;
                    let text = match kind {
                        DepthKind::Metric { max_depth } => format!("metric {max_depth}"),
                        DepthKind::Relative => "relative".into(),
                    };
                    cache.write(KIND, text.as_bytes()).map_err(err)?;
                    kind
                }
                None => match cache.read(KIND).as_deref().map(String::from_utf8_lossy) {
                    Some(t) if t == "relative" => DepthKind::Relative,
                    Some(t) => DepthKind::Metric {
                        max_depth: t
                            .strip_prefix("metric ")
                            .and_then(|d| d.parse().ok())
                            .unwrap_or(20.0),
                    },
                    None => match metric {
                        Some(m) => DepthKind::Metric { max_depth: *m },
                        None => DepthKind::Relative,
                    },
                },
            };
            let (relative, max_depth) = match kind {
                DepthKind::Metric { max_depth } => (false, max_depth as f64),
                DepthKind::Relative => (true, 0.0),
            };
            // The head's sigmoid saturates at its maximum: those points carry no depth.
            Ok(finish(files, relative, 0.95 * max_depth, reused))
        }
    }
}

/// The checkpoint's kind, `relative` or `metric <max depth>`, in the cache.
const KIND: &str = "kind.txt";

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
        files,
        relative,
        // Ten times a frame's median depth bounds a relative map.
        max_depth: if relative { 10.0 } else { max_depth },
        reused,
    }
}

/// The depth source a run uses when none is named: the sensor's where the
/// input has one, else the model when weights are given.
pub fn default_choice(input: &RunInput, weights: Option<&Path>) -> Option<DepthChoice> {
    if input.has_sensor_depth() {
        Some(DepthChoice::Sensor)
    } else {
        weights.map(|w| DepthChoice::Model {
            weights: w.to_path_buf(),
            config: None,
            v1: false,
            metric: None,
            size: 518,
        })
    }
}
