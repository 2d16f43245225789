//! Depth-Anything as a depth source: maps estimated per frame into the
//! stage's cache (a killed run resumes at the frame it was on), with the
//! reading, the GPU and the writing overlapped.

use std::path::{Path, PathBuf};

use super::{
    check_size, decode_map, err, finish, DepthInputs, DepthSource, DepthStageOutput, MapFile,
};
use crate::depth::{output, ConfigSource, DepthEstimator, DepthKind, Version};
use crate::geometry::depth::DepthUnit;
use crate::geometry::DepthMap;
use crate::gpu::GpuContext;
use crate::pipeline::{file_identity, PipelineError, StageCache};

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

/// What one frame's map is written as: `(file name, bytes)` in the stage's
/// folder.
pub type MapFiles = Vec<(String, Vec<u8>)>;

/// Depth-Anything over `frames` (`(stem, image)`, decoded as they are
/// pulled) into `cache`, with the reading, the GPU and the writing
/// overlapped: a reader thread decodes and prepares the next frames while
/// the GPU infers, and a writer thread encodes and writes each map
/// (`encode` gives its files) while the GPU goes on. A frame all of whose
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
