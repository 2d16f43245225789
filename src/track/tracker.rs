//! The whole offline tracker: feature grids per resolution, query features,
//! and per chunk of queries the cost-volume estimate followed by the PIPs
//! refinement at each resolution, as tapnet's `TAPIR.forward` runs them.

use std::path::Path;

use super::backbone::{Backbone, FeatureGrids, FrameResize};
use super::clip::Query;
use super::clip::{Clip, PointTracker, Tracks};
use super::config::{TapirConfig, TapirVariant, Temporal, TrackError};
use super::cost_volume::{CostVolumeHead, SoftArgmax};
use super::refine::{tile_queries, update, Mixer, MixerInput, PatchSampling, TrackState, FEATURE};
use crate::geometry::ImageSize;
use crate::gpu::{GpuContext, Result as GpuResult, Tensor, Weights};
use crate::ops::{AvgPool2, Permute, Unary};

/// A loaded TAPIR or BootsTAPIR network.
pub struct Tapir {
    config: TapirConfig,
    pub(super) backbone: Backbone,
    pub(super) head: CostVolumeHead,
    pub(super) mixer: Mixer,
}

impl Tapir {
    /// Opens a safetensors checkpoint (tapnet's torch state_dict names),
    /// detects the variant and uploads it. `temporal` selects the online
    /// model's causal convolutions; it must match the checkpoint.
    pub fn load(
        ctx: &GpuContext,
        path: impl AsRef<Path>,
        variant: Option<TapirVariant>,
        temporal: Temporal,
    ) -> Result<Self, TrackError> {
        let weights = Weights::open(path)?;
        let config = TapirConfig::detect(&weights, variant, temporal)?;
        Self::from_weights(ctx, &weights, config)
    }

    /// Uploads a checkpoint already matched to `config`.
    pub fn from_weights(
        ctx: &GpuContext,
        weights: &Weights,
        config: TapirConfig,
    ) -> Result<Self, TrackError> {
        config.check(weights)?;
        Ok(Self {
            backbone: Backbone::load(ctx, weights, &config)?,
            head: CostVolumeHead::load(ctx, weights)?,
            mixer: Mixer::load(ctx, weights, &config)?,
            config,
        })
    }

    /// The hyper-parameters (the softmax temperature may be changed here).
    pub fn config(&self) -> &TapirConfig {
        &self.config
    }

    /// Mutable hyper-parameters, e.g. the softmax temperature.
    pub fn config_mut(&mut self) -> &mut TapirConfig {
        &mut self.config
    }
}

/// tapnet's `generate_default_resolutions`: log-spaced sizes from the
/// training size to the full size (multiples of 8, rounded down), one level
/// per doubling.
pub fn default_resolutions(full: (usize, usize), train: (usize, usize)) -> Vec<(usize, usize)> {
    if full == train {
        return vec![train];
    }
    let ratio = |f: usize, t: usize| (f as f64 / t as f64).log2();
    let levels = (ratio(full.0, train.0).max(ratio(full.1, train.1)).ceil() as i64 + 1).max(1);
    if levels <= 1 {
        return vec![train];
    }
    let (h, w) = (full.0 as f64, full.1 as f64);
    let (lh, lw) = (train.0 as f64, train.1 as f64);
    (0..levels)
        .map(|i| {
            let e = i as f64 / (levels - 1) as f64;
            // Python's round() is half-to-even; // 8 floors.
            let size = |l: f64, f: f64| {
                (((l * (f / l).powf(e)).round_ties_even() / 8.0).floor() * 8.0) as usize
            };
            (size(lh, h), size(lw, w))
        })
        .collect()
}

/// Options of a [`Tracker`].
#[derive(Clone, Debug, PartialEq)]
pub struct TrackOptions {
    /// Queries per chunk (tapnet: 64); lowered when a chunk's mixer
    /// activations would exceed the binding limit. Results do not depend on it.
    pub query_chunk_size: usize,
    /// Refinement resolutions (height, width), multiples of 8; `None` picks
    /// tapnet's defaults for the input size.
    pub refinement_resolutions: Option<Vec<(usize, usize)>>,
    /// Patch coordinate convention (see [`PatchSampling`]).
    pub sampling: PatchSampling,
    /// How frames are resized to each feature resolution (see [`FrameResize`]).
    pub resize: FrameResize,
    /// At most this many frames per backbone pass and grid slab (`None`:
    /// as many as the binding limit allows). Results do not depend on it.
    pub max_slab_frames: Option<usize>,
    /// Wait for the GPU between phases so [`Tracker::timings`] separates the
    /// cost volume from the refinement (costs a little speed).
    pub profile: bool,
}

/// Wall time of the phases of the last [`Tracker`] call, in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackTimes {
    /// Backbone and query features at every resolution.
    pub grids: f64,
    /// Cost-volume estimates (only separated with [`TrackOptions::profile`];
    /// otherwise counted in `refinement`).
    pub cost_volume: f64,
    /// Refinement iterations and downloads.
    pub refinement: f64,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            query_chunk_size: 64,
            refinement_resolutions: None,
            sampling: PatchSampling::Raster,
            resize: FrameResize::Jax,
            max_slab_frames: None,
            profile: false,
        }
    }
}

/// Feature grids of frames `frame0 ..` at one resolution.
struct Slab {
    frame0: usize,
    grids: FeatureGrids,
    /// BootsTAPIR's extra level: the lowres grid average-pooled 2×2.
    pooled: Option<Tensor>,
}

impl Slab {
    /// The refinement pyramid, hires first.
    fn pyramid(&self) -> Vec<&Tensor> {
        let mut v = vec![&self.grids.hires, &self.grids.lowres];
        v.extend(self.pooled.as_ref());
        v
    }
}

/// Everything computed at one resolution.
struct Level {
    slabs: Vec<Slab>,
    /// Query features `[N, 256]` and `[N, 128]` on the host (uploaded per chunk).
    q_lowres: Vec<f32>,
    q_hires: Vec<f32>,
}

/// A tracker for one video shape: the resolutions, slab and chunk sizes are
/// fixed at construction, and every chunk and call reuses the pooled GPU
/// buffers of the first (the equivalent of the paper compiling TAPIR for a
/// fixed shape).
pub struct Tracker<'m> {
    model: &'m Tapir,
    frames: usize,
    size: (usize, usize),
    options: TrackOptions,
    /// Initial resolution first, then the refinement resolutions.
    resolutions: Vec<(usize, usize)>,
    slab_frames: Vec<usize>,
    chunk: usize,
    timings: std::cell::Cell<TrackTimes>,
}

/// What [`Tracker::run`] returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Keep {
    /// Only the final tracks.
    Final,
    /// Every estimate: the cost volume's, each refinement iteration's, the final.
    Iterations,
}

impl<'m> Tracker<'m> {
    /// Plans tracking of `frames` frames of `size`.
    pub fn new(
        ctx: &GpuContext,
        model: &'m Tapir,
        frames: usize,
        size: ImageSize,
        options: TrackOptions,
    ) -> Result<Self, TrackError> {
        // (height, width), as tapnet sizes its grids, from here on.
        let size = (size.height, size.width);
        let initial = model.config.initial_resolution;
        let refinement = options
            .refinement_resolutions
            .clone()
            .unwrap_or_else(|| default_resolutions(size, initial));
        let mut resolutions = vec![initial];
        resolutions.extend(refinement);
        if let Some(r) = resolutions
            .iter()
            .find(|r| r.0 % 8 != 0 || r.1 % 8 != 0 || r.0 == 0 || r.1 == 0)
        {
            return Err(TrackError::Input(format!(
                "resolution {r:?} is not a positive multiple of 8"
            )));
        }
        if frames == 0 {
            return Err(TrackError::Input("no frames".into()));
        }
        let limit = ctx.max_binding_bytes() as usize;
        // The largest per-frame tensors of a backbone pass: the input (at the
        // video size and after resizing) and the 64-channel half-resolution
        // activations; half the binding limit leaves room for temporaries.
        let slab_frames = resolutions
            .iter()
            .map(|&(h, w)| {
                let per_frame = (64 * h * w).max(12 * size.0 * size.1).max(12 * h * w);
                (limit / 2 / per_frame)
                    .clamp(1, frames)
                    .min(options.max_slab_frames.unwrap_or(usize::MAX).max(1))
            })
            .collect();
        // The mixer's widest activation is [chunk·T, 2048] floats.
        let fits = (limit / (frames * 4 * model.config.mixer_hidden * 4)).max(1);
        let chunk = options.query_chunk_size.clamp(1, fits);
        Ok(Self {
            model,
            frames,
            size,
            options,
            resolutions,
            slab_frames,
            chunk,
            timings: Default::default(),
        })
    }

    /// The resolutions used: the initial one, then each refinement resolution.
    pub fn resolutions(&self) -> &[(usize, usize)] {
        &self.resolutions
    }

    /// Phase times of the last call.
    pub fn timings(&self) -> TrackTimes {
        self.timings.get()
    }

    /// Queries per chunk actually used.
    pub fn query_chunk_size(&self) -> usize {
        self.chunk
    }

    /// Frames per backbone pass and grid slab at each of
    /// [`Tracker::resolutions`]: fewer than the clip's where the device's
    /// binding limit or `max_slab_frames` splits it.
    pub fn slab_frames(&self) -> &[usize] {
        &self.slab_frames
    }
}

/// The loaded model as a point tracker with [`TrackOptions::default`]: a
/// [`Tracker`] sized to each clip it is given (the pipeline's chunks).
impl PointTracker for Tapir {
    fn track_with_progress(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Tracks, TrackError> {
        Tracker::new(ctx, self, clip.len(), clip.size(), TrackOptions::default())?
            .track_with_progress(ctx, clip, queries, progress)
    }
}

impl PointTracker for Tracker<'_> {
    /// [`Tracker::track`], calling `progress(done, total)` after each backbone
    /// slab and each query chunk.
    fn track_with_progress(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Tracks, TrackError> {
        Ok(self
            .run(ctx, clip, queries, Keep::Final, progress)?
            .pop()
            .expect("final tracks"))
    }
}

impl Tracker<'_> {
    /// Every estimate the network makes, for inspection and parity tests:
    /// the cost-volume estimate, each refinement iteration, and last the
    /// outputs [`Tracker::track`] returns (the mean of each resolution's
    /// last iteration).
    pub fn track_iterations(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
    ) -> Result<Vec<Tracks>, TrackError> {
        self.run(ctx, clip, queries, Keep::Iterations, &mut |_, _| {})
    }

    fn run(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
        keep: Keep,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Tracks>, TrackError> {
        let clip_size = clip.size();
        if (clip.len(), (clip_size.height, clip_size.width)) != (self.frames, self.size) {
            return Err(TrackError::Input(format!(
                "the tracker was built for {} frames of {:?}, the clip has {} of {:?}",
                self.frames,
                self.size,
                clip.len(),
                clip.size()
            )));
        }
        if let Some((i, q)) = queries
            .iter()
            .enumerate()
            .find(|(_, q)| !(q.x.is_finite() && q.y.is_finite()) || q.frame >= self.frames)
        {
            return Err(TrackError::Input(format!(
                "query {i} {q:?} is not on a frame 0..{} at finite pixels",
                self.frames
            )));
        }
        // tapnet's (t, y, x) from here on.
        let queries: Vec<[f32; 3]> = queries.iter().map(Query::tyx).collect();
        let queries = &queries[..];
        // Grids once per distinct resolution (256 is usually both the
        // initial and the first refinement resolution).
        let mut unique: Vec<((usize, usize), usize)> = Vec::new();
        for (i, &r) in self.resolutions.iter().enumerate() {
            if !unique.iter().any(|&(u, _)| u == r) {
                unique.push((r, self.slab_frames[i]));
            }
        }
        let level_of: Vec<usize> = self
            .resolutions
            .iter()
            .map(|r| unique.iter().position(|(u, _)| u == r).expect("listed"))
            .collect();
        let chunks = queries.len().div_ceil(self.chunk);
        let total = chunks
            + unique
                .iter()
                .map(|&(_, s)| self.frames.div_ceil(s))
                .sum::<usize>();
        let mut done = 0;
        let mut levels = Vec::new();
        let mut times = TrackTimes::default();
        let clock = std::time::Instant::now();
        for &(r, slab) in &unique {
            levels.push(self.level(ctx, clip, r, slab, queries, &mut || {
                done += 1;
                progress(done, total);
            })?);
        }
        times.grids = clock.elapsed().as_secs_f64();
        let cfg = &self.model.config;
        let initial = cfg.initial_resolution;
        let (t, n_all) = (self.frames, queries.len());
        let mut outputs: Vec<Tracks> = Vec::new();
        let iterations = 1 + cfg.pips_iterations * (self.resolutions.len() - 1);
        if keep == Keep::Iterations {
            outputs = (0..iterations).map(|_| self.empty(n_all)).collect();
        }
        let mut fin = self.empty(n_all);
        let argmax = SoftArgmax {
            temperature: cfg.softmax_temperature,
            threshold: 5.0,
            scale: (
                initial.1 as f32 / levels[0].slabs[0].grids.lowres.dim(2) as f32,
                initial.0 as f32 / levels[0].slabs[0].grids.lowres.dim(1) as f32,
            ),
        };
        let input = MixerInput {
            patch: cfg.patch_size,
            initial,
            sampling: self.options.sampling,
        };
        let (vh, vw) = (self.size.0 as f32, self.size.1 as f32);
        for q0 in (0..n_all).step_by(self.chunk) {
            let mut phase = clock.elapsed().as_secs_f64();
            let n = self.chunk.min(n_all - q0);
            let rows = q0..q0 + n;
            let pts: Vec<f32> = queries[rows.clone()]
                .iter()
                .flat_map(|&[qt, y, x]| [qt, y * initial.0 as f32 / vh, x * initial.1 as f32 / vw])
                .collect();
            let pts = Tensor::from_slice(ctx, &pts, &[n, 3])?;
            let l0 = &levels[level_of[0]];
            let q_low = Tensor::from_slice(ctx, &l0.q_lowres[q0 * 256..(q0 + n) * 256], &[n, 256])?;
            let mut state = TrackState {
                pos: Tensor::zeros(ctx, &[n, t, 2])?,
                logits: Tensor::zeros(ctx, &[n, t, 2])?,
                feat: Tensor::uninit(ctx, &[n, t, FEATURE])?,
            };
            for s in &l0.slabs {
                self.model.head.forward(
                    ctx,
                    &q_low,
                    &s.grids.lowres,
                    &pts,
                    &argmax,
                    s.frame0,
                    &state.pos,
                    &state.logits,
                )?;
            }
            if self.options.profile {
                ctx.sync()?;
                let now = clock.elapsed().as_secs_f64();
                times.cost_volume += now - phase;
                phase = now;
            }
            let copy = Unary::scale(1.0);
            let initial_logits = copy.forward(ctx, &state.logits)?;
            let scale = (vw / initial.1 as f32, vh / initial.0 as f32);
            let refinements = (self.resolutions.len() - 1) as f32;
            if keep == Keep::Iterations {
                outputs[0].set(q0, &download(ctx, &state, scale)?, 1.0, false);
            }
            for r in 1..self.resolutions.len() {
                let level = &levels[level_of[r]];
                let (rh, rw) = self.resolutions[r];
                if r > 1 {
                    state.logits = copy.forward(ctx, &initial_logits)?;
                }
                let q_hi =
                    Tensor::from_slice(ctx, &level.q_hires[q0 * 128..(q0 + n) * 128], &[n, 128])?;
                let q_lo =
                    Tensor::from_slice(ctx, &level.q_lowres[q0 * 256..(q0 + n) * 256], &[n, 256])?;
                tile_queries(ctx, &q_hi, &q_lo, &state.feat)?;
                let width = input.width(2 + cfg.pyramid_level());
                for it in 0..cfg.pips_iterations {
                    let mixer_in = Tensor::uninit(ctx, &[n, t, width])?;
                    for s in &level.slabs {
                        input.forward(ctx, &state, &s.pyramid(), s.frame0, &mixer_in)?;
                    }
                    let res = self.model.mixer.forward(ctx, &mixer_in)?;
                    update(
                        ctx,
                        &res,
                        &state,
                        (initial.1 as f32 / rw as f32, initial.0 as f32 / rh as f32),
                    )?;
                    if keep == Keep::Iterations {
                        let k = 1 + (r - 1) * cfg.pips_iterations + it;
                        outputs[k].set(q0, &download(ctx, &state, scale)?, 1.0, false);
                    }
                }
                // The outputs average the last iteration of every resolution.
                fin.set(q0, &download(ctx, &state, scale)?, 1.0 / refinements, true);
            }
            done += 1;
            progress(done, total);
            times.refinement += clock.elapsed().as_secs_f64() - phase;
        }
        self.timings.set(times);
        outputs.push(fin);
        Ok(outputs)
    }

    fn empty(&self, n: usize) -> Tracks {
        let nt = n * self.frames;
        Tracks {
            points: n,
            frames: self.frames,
            tracks: vec![0.0; 2 * nt],
            occlusion: vec![0.0; nt],
            expected_dist: vec![0.0; nt],
        }
    }

    /// Grids at one resolution, slab by slab, and the query features on them.
    fn level(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        resolution: (usize, usize),
        slab_frames: usize,
        queries: &[[f32; 3]],
        progress: &mut dyn FnMut(),
    ) -> Result<Level, TrackError> {
        let n = queries.len();
        let mut q_lowres = vec![0f32; n * 256];
        let mut q_hires = vec![0f32; n * 128];
        let mut slabs = Vec::new();
        for frame0 in (0..self.frames).step_by(slab_frames) {
            let f = slab_frames.min(self.frames - frame0);
            let frames = clip.upload(ctx, frame0..frame0 + f)?;
            let grids =
                self.model
                    .backbone
                    .forward(ctx, &frames, resolution, self.options.resize)?;
            let pooled = (self.model.config.pyramid_level() > 0)
                .then(|| pool(ctx, &grids.lowres))
                .transpose()?;
            // A query at frame t blends frames floor(t) and floor(t) + 1 (tapnet
            // samples trilinearly with border padding); each slab adds the
            // frames it holds.
            let mut picks = Vec::new();
            let mut rows = Vec::new();
            for (i, &[qt, y, x]) in queries.iter().enumerate() {
                let f0 = qt.floor();
                let frac = qt - f0;
                for (frame, w) in [(f0 as usize, 1.0 - frac), (f0 as usize + 1, frac)] {
                    if w > 0.0 && (frame0..frame0 + f).contains(&frame) {
                        picks.push([(frame - frame0) as f32, y, x]);
                        rows.push((i, w));
                    }
                }
            }
            if !picks.is_empty() {
                let (lo, hi) = grids.sample(ctx, &picks, self.size)?;
                let (lo, hi) = (lo.to_vec(ctx)?, hi.to_vec(ctx)?);
                for (k, &(i, w)) in rows.iter().enumerate() {
                    for c in 0..256 {
                        q_lowres[i * 256 + c] += w * lo[k * 256 + c];
                    }
                    for c in 0..128 {
                        q_hires[i * 128 + c] += w * hi[k * 128 + c];
                    }
                }
            }
            slabs.push(Slab {
                frame0,
                grids,
                pooled,
            });
            progress();
        }
        Ok(Level {
            slabs,
            q_lowres,
            q_hires,
        })
    }
}

/// A chunk's state on the host, positions scaled by `scale` (x, y) to input pixels.
pub(super) fn download(
    ctx: &GpuContext,
    state: &TrackState,
    scale: (f32, f32),
) -> GpuResult<Tracks> {
    let (n, t) = (state.pos.dim(0), state.pos.dim(1));
    let pos = state.pos.to_vec(ctx)?;
    let logits = state.logits.to_vec(ctx)?;
    Ok(Tracks {
        points: n,
        frames: t,
        tracks: pos
            .chunks(2)
            .flat_map(|p| [p[0] * scale.0, p[1] * scale.1])
            .collect(),
        occlusion: logits.iter().step_by(2).copied().collect(),
        expected_dist: logits.iter().skip(1).step_by(2).copied().collect(),
    })
}

/// `F.avg_pool3d(x, (2, 2, 1))` on channels-last `[F, h, w, C]`: 2×2 over h and w.
pub(super) fn pool(ctx: &GpuContext, lowres: &Tensor) -> GpuResult<Tensor> {
    let first = Permute {
        perm: vec![0, 3, 1, 2],
    }
    .forward(ctx, lowres)?;
    let pooled = AvgPool2.forward(ctx, &first)?;
    Permute {
        perm: vec![0, 2, 3, 1],
    }
    .forward(ctx, &pooled)
}
