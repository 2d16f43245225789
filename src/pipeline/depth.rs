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

/// The input's depth sensor (a TUM RGB-D folder's `depth.txt`).
pub struct SensorDepth;

/// A folder of maps named by the frames' stems.
pub struct FolderDepth {
    /// The folder.
    pub dir: PathBuf,
    /// The maps are relative disparity, not metres.
    pub relative: bool,
}

/// Depth-Anything (V1 or V2, relative or metric) from a checkpoint.
pub struct ModelDepth {
    /// The checkpoint.
    pub weights: PathBuf,
    /// Hugging Face `config.json` (`None`: beside the weights, else inferred).
    pub config: Option<PathBuf>,
    /// Without a config: V1.
    pub v1: bool,
    /// Without a config: metric with this maximum depth.
    pub metric: Option<f32>,
    /// Target side of the network input.
    pub size: usize,
}

impl DepthChoice {
    /// The source this choice names.
    pub fn source(&self) -> Box<dyn DepthSource> {
        match self {
            DepthChoice::Sensor => Box::new(SensorDepth),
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

impl DepthSource for SensorDepth {
    fn name(&self) -> String {
        "the sensor's".into()
    }

    fn is_sensor(&self) -> bool {
        true
    }

    fn maps(
        &self,
        _: &GpuContext,
        from: &DepthInputs,
        _: &Path,
        _: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        let input = from.input;
        let check = |m: &DepthMap, p: &Path| check_size(m, p, input);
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
}

impl DepthSource for FolderDepth {
    fn name(&self) -> String {
        format!(
            "{} maps from {}",
            if self.relative { "relative" } else { "metric" },
            self.dir.display()
        )
    }

    fn maps(
        &self,
        _: &GpuContext,
        from: &DepthInputs,
        _: &Path,
        _: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        let (input, folder, relative) = (from.input, &self.dir, &self.relative);
        let check = |m: &DepthMap, p: &Path| check_size(m, p, input);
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
}

impl DepthSource for ModelDepth {
    fn name(&self) -> String {
        format!("Depth-Anything from {}", self.weights.display())
    }

    fn check(&self) -> Result<(), PipelineError> {
        if self.weights.is_file() {
            return Ok(());
        }
        Err(err(format!(
            "--depth-weights {}: no such file. Depth-Anything checkpoints (V1, V2, V2 Metric) \
             and where to get them: weights/README.md",
            self.weights.display()
        )))
    }

    fn maps(
        &self,
        ctx: &GpuContext,
        from: &DepthInputs,
        dir: &Path,
        log: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        self.check()?;
        let input = from.input;
        let check = |m: &DepthMap, p: &Path| check_size(m, p, input);
        let (weights, config, v1, metric, size) = (
            &self.weights,
            &self.config,
            &self.v1,
            &self.metric,
            &self.size,
        );
        let key = serde_json::json!({
            "frames_fnv1a": input.frames_hash, "weights": file_identity(weights),
            "config": config.as_deref().map(file_identity), "v1": v1, "metric": metric,
            "size": size, "version": 1,
        });
        let mut cache = StageCache::open(dir, "depth", &key).map_err(err)?;
        let npy = |stem: &str| vec![format!("{stem}.npy")];
        let all_cached = input.stems.iter().all(|s| {
            cache
                .read(&npy(s)[0])
                .and_then(|b| decode_map(&b, &cache.path(&npy(s)[0]), DepthUnit::Metres).ok())
                .is_some()
        });
        // The model is loaded only when a frame needs it.
        let mut model: Option<DepthEstimator> = None;
        let mut reused = true;
        if !all_cached {
            reused = false;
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
            let frames =
                (0..input.len()).map(|i| input.frame(i).map(|f| (input.stems[i].clone(), f)));
            let total = input.len();
            let mut seen = 0;
            estimate_into(
                ctx,
                &m,
                frames,
                &mut cache,
                &npy,
                &|stem, map| Ok(vec![(format!("{stem}.npy"), output::encode_npy(map))]),
                &mut |stem, computed| {
                    seen += 1;
                    if computed {
                        log(&format!("depth: frame {seen}/{total} ({stem})"));
                    }
                },
            )?;
            model = Some(m);
        }
        let mut files = Vec::with_capacity(input.len());
        for stem in &input.stems {
            let name = format!("{stem}.npy");
            let m = cache
                .read(&name)
                .ok_or_else(|| {
                    err(format!(
                        "{}: missing after estimation",
                        cache.path(&name).display()
                    ))
                })
                .and_then(|b| decode_map(&b, &cache.path(&name), DepthUnit::Metres))?;
            check(&m, &cache.path(&name))?;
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

/// What one frame's map is written as: `(file name, bytes)` in the stage's
/// folder.
pub type MapFiles = Vec<(String, Vec<u8>)>;

/// Depth-Anything over `frames` (`(stem, image)`, decoded as they are
/// pulled) into `cache`, with the reading, the GPU and the writing
/// overlapped: a reader thread decodes and prepares the next frames while
/// the GPU infers, and a writer thread encodes and writes each map
/// ([`encode`] gives its files) while the GPU goes on. A frame all of whose
/// files `names(stem)` the cache holds intact is skipped without being
/// prepared. `progress(stem, computed)` is called per frame. Returns the
/// frames computed and skipped. The one estimation loop of the pipeline's
/// model depth and the `depth` command.
pub fn estimate_into<I, E>(
    ctx: &GpuContext,
    estimator: &DepthEstimator,
    frames: I,
    cache: &mut StageCache,
    names: &(dyn Fn(&str) -> Vec<String> + Sync),
    encode: &(dyn Fn(&str, &DepthMap) -> Result<MapFiles, String> + Sync),
    progress: &mut dyn FnMut(&str, bool),
) -> Result<(usize, usize), PipelineError>
where
    I: Iterator<Item = Result<(String, image::RgbImage), E>> + Send,
    E: std::fmt::Display + Send,
{
    let cache = std::sync::Mutex::new(cache);
    let lock = || cache.lock().unwrap_or_else(|p| p.into_inner());
    let preprocess = estimator.preprocess;
    let (mut done, mut skipped) = (0, 0);
    std::thread::scope(|scope| -> Result<(), PipelineError> {
        let (to_gpu, from_reader) = std::sync::mpsc::sync_channel(2);
        let (to_writer, from_gpu) = std::sync::mpsc::sync_channel::<(String, DepthMap)>(2);
        let lock = &lock;
        scope.spawn(move || {
            for frame in frames {
                let job = frame.map_err(|e| err(e)).map(|(stem, image)| {
                    let done = names(&stem).iter().all(|o| lock().reusable(o));
                    let prepared = (!done).then(|| preprocess.prepare(&image));
                    (stem, prepared)
                });
                let failed = job.is_err();
                if to_gpu.send(job).is_err() || failed {
                    break;
                }
            }
        });
        let writer = scope.spawn(move || -> Result<(), PipelineError> {
            for (stem, map) in from_gpu {
                let files = encode(&stem, &map).map_err(err)?;
                let mut cache = lock();
                for (name, bytes) in files {
                    cache.write(&name, &bytes).map_err(err)?;
                }
            }
            Ok(())
        });
        let gpu = (|| -> Result<(), PipelineError> {
            for job in from_reader {
                let (stem, prepared) = job?;
                let Some(prepared) = prepared else {
                    skipped += 1;
                    progress(&stem, false);
                    continue;
                };
                let map = estimator.infer(ctx, &prepared).map_err(err)?;
                done += 1;
                progress(&stem, true);
                if to_writer.send((stem, map)).is_err() {
                    break; // the writer failed; its error is reported below
                }
            }
            Ok(())
        })();
        drop(to_writer);
        let written = writer.join().expect("depth writer thread panicked");
        gpu.and(written)
    })?;
    Ok((done, skipped))
}
