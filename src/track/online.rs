//! Online tracking with the causal BootsTAPIR: frames arrive one at a time
//! and each is tracked from the frames before it, as tapnet's live demo runs
//! `estimate_trajectories` with a `causal_context`.

use image::RgbImage;

use super::backbone::{FeatureGrids, FrameResize};
use super::clip::{Clip, Tracks};
use super::config::TrackError;
use super::cost_volume::SoftArgmax;
use super::refine::{tile_queries, update, CausalState, MixerInput, TrackState, FEATURE};
use super::tracker::{default_resolutions, download, pool, Tapir, TrackOptions};
use crate::gpu::{GpuContext, Result as GpuResult, Tensor};
use crate::ops::Unary;

/// One chunk of queries: their features per resolution and the mixer state
/// of each refinement iteration.
struct Chunk {
    first: usize,
    /// Per distinct resolution.
    features: Vec<QueryFeatures>,
    states: Vec<CausalState>,
    /// Query points with t = −1: the online model has no query frame to pin.
    unpinned: Tensor,
}

/// A causal tracker fed frame by frame. Queries are points of the first
/// frame (the one given to [`OnlineTracker::new`]), and any of them can be
/// replaced by a point of a later frame ([`OnlineTracker::replace_queries`]);
/// each [`OnlineTracker::step`] returns their positions on the new frame from
/// what the network has seen so far (the last refinement iteration, as the
/// live demo reports it).
pub struct OnlineTracker<'m> {
    model: &'m Tapir,
    size: (usize, usize),
    resolutions: Vec<(usize, usize)>,
    unique: Vec<(usize, usize)>,
    level_of: Vec<usize>,
    input: MixerInput,
    resize: FrameResize,
    chunks: Vec<Chunk>,
    points: usize,
    seen: usize,
    /// The grids of the frame the queries were last taken from, which the
    /// next step is usually given (tapnet's live loop tracks the query frame
    /// first): that step reuses them instead of running the backbone again.
    pending: Option<(RgbImage, Vec<Level>)>,
}

/// One frame's grids at one distinct resolution, with the pooled lowres
/// grid where the model reads a third pyramid level.
type Level = (FeatureGrids, Option<Tensor>);

/// Query features (hires `[n, 128]`, lowres `[n, 256]`) at one distinct
/// resolution.
type QueryFeatures = (Tensor, Tensor);

impl<'m> OnlineTracker<'m> {
    /// Query features of `points` (y, x) in pixels of `query_frame`, and a
    /// zero causal state. The model must be a causal checkpoint loaded with
    /// `causal = true`.
    pub fn new(
        ctx: &GpuContext,
        model: &'m Tapir,
        query_frame: &RgbImage,
        points: &[[f32; 2]],
        options: &TrackOptions,
    ) -> Result<Self, TrackError> {
        let cfg = model.config();
        if !cfg.causal {
            return Err(TrackError::Input(
                "online tracking needs the causal model (causal_bootstapir_checkpoint, loaded with \
                 causal = true); offline weights use both past and future frames"
                    .into(),
            ));
        }
        let size = (query_frame.height() as usize, query_frame.width() as usize);
        let initial = cfg.initial_resolution;
        let mut resolutions = vec![initial];
        resolutions.extend(
            options
                .refinement_resolutions
                .clone()
                .unwrap_or_else(|| default_resolutions(size, initial)),
        );
        let mut unique: Vec<(usize, usize)> = Vec::new();
        for r in &resolutions {
            if !unique.contains(r) {
                unique.push(*r);
            }
        }
        let level_of = resolutions
            .iter()
            .map(|r| unique.iter().position(|u| u == r).expect("listed"))
            .collect();
        let (per_level, levels) =
            query_features(ctx, model, &unique, options.resize, query_frame, points)?;
        let iterations = cfg.pips_iterations * (resolutions.len() - 1);
        let chunk = options.query_chunk_size.max(1);
        let mut chunks = Vec::new();
        for first in (0..points.len()).step_by(chunk) {
            let n = chunk.min(points.len() - first);
            let slice = |t: &Tensor, c: usize| -> GpuResult<Tensor> {
                let v = t.to_vec(ctx)?;
                Tensor::from_slice(ctx, &v[first * c..(first + n) * c], &[n, c])
            };
            let features = per_level
                .iter()
                .map(|(hi, lo)| Ok((slice(hi, 128)?, slice(lo, 256)?)))
                .collect::<GpuResult<Vec<_>>>()?;
            let states = (0..iterations)
                .map(|_| model.mixer.initial_state(ctx, n))
                .collect::<GpuResult<Vec<_>>>()?;
            let pts: Vec<f32> = (0..n).flat_map(|_| [-1.0, 0.0, 0.0]).collect();
            chunks.push(Chunk {
                first,
                features,
                states,
                unpinned: Tensor::from_slice(ctx, &pts, &[n, 3])?,
            });
        }
        Ok(Self {
            model,
            size,
            resolutions,
            unique,
            level_of,
            input: MixerInput {
                patch: cfg.patch_size,
                initial,
                sampling: options.sampling,
            },
            resize: options.resize,
            chunks,
            points: points.len(),
            seen: 0,
            pending: Some((query_frame.clone(), levels)),
        })
    }

    /// Replaces queries while streaming, as tapnet's live demo adds a clicked
    /// point: each `(index, [y, x])` makes track `index` follow the point
    /// (y, x) in pixels of `frame` — the frame about to be passed to
    /// [`OnlineTracker::step`] — with its past forgotten (features from
    /// `frame`, zero causal state, as `update_query_features` does). The
    /// other tracks are untouched.
    pub fn replace_queries(
        &mut self,
        ctx: &GpuContext,
        frame: &RgbImage,
        updates: &[(usize, [f32; 2])],
    ) -> Result<(), TrackError> {
        self.check_size(frame)?;
        if let Some(&(i, _)) = updates.iter().find(|(i, _)| *i >= self.points) {
            return Err(TrackError::Input(format!(
                "query {i} does not exist: the tracker follows {} points",
                self.points
            )));
        }
        let points: Vec<[f32; 2]> = updates.iter().map(|&(_, p)| p).collect();
        let (per_level, levels) =
            query_features(ctx, self.model, &self.unique, self.resize, frame, &points)?;
        self.pending = Some((frame.clone(), levels));
        let host = per_level
            .iter()
            .map(|(hi, lo)| Ok((hi.to_vec(ctx)?, lo.to_vec(ctx)?)))
            .collect::<GpuResult<Vec<_>>>()?;
        for (u, &(index, _)) in updates.iter().enumerate() {
            let chunk = self
                .chunks
                .iter()
                .find(|c| index < c.first + c.unpinned.dim(0))
                .expect("chunks cover every point");
            let row = index - chunk.first;
            for ((hi, lo), (hi_new, lo_new)) in chunk.features.iter().zip(&host) {
                hi.write_at(ctx, row * 128, &hi_new[u * 128..(u + 1) * 128])?;
                lo.write_at(ctx, row * 256, &lo_new[u * 256..(u + 1) * 256])?;
            }
            for state in &chunk.states {
                state.reset_row(ctx, row)?;
            }
        }
        Ok(())
    }

    fn check_size(&self, frame: &RgbImage) -> Result<(), TrackError> {
        let size = (frame.height() as usize, frame.width() as usize);
        if size != self.size {
            return Err(TrackError::Input(format!(
                "frame {} is {}x{}, the tracker was started on {}x{}",
                self.seen, size.1, size.0, self.size.1, self.size.0
            )));
        }
        Ok(())
    }

    /// Frames tracked so far.
    pub fn frames_seen(&self) -> usize {
        self.seen
    }

    /// Tracks the queries on the next frame: a [`Tracks`] of one frame.
    pub fn step(&mut self, ctx: &GpuContext, frame: &RgbImage) -> Result<Tracks, TrackError> {
        self.check_size(frame)?;
        let cfg = self.model.config();
        let levels = match self.pending.take() {
            Some((seen, levels)) if seen.as_raw() == frame.as_raw() => levels,
            _ => frame_levels(ctx, self.model, &self.unique, self.resize, frame)?,
        };
        let initial = cfg.initial_resolution;
        let lowres0 = &levels[self.level_of[0]].0.lowres;
        let argmax = SoftArgmax {
            temperature: cfg.softmax_temperature,
            threshold: 5.0,
            scale: (
                initial.1 as f32 / lowres0.dim(2) as f32,
                initial.0 as f32 / lowres0.dim(1) as f32,
            ),
        };
        let scale = (
            self.size.1 as f32 / initial.1 as f32,
            self.size.0 as f32 / initial.0 as f32,
        );
        let mut out = Tracks {
            points: self.points,
            frames: 1,
            tracks: vec![0.0; 2 * self.points],
            occlusion: vec![0.0; self.points],
            expected_dist: vec![0.0; self.points],
        };
        let copy = Unary::scale(1.0);
        let width = self.input.width(2 + cfg.pyramid_level());
        for chunk in &self.chunks {
            let n = chunk.unpinned.dim(0);
            let mut state = TrackState {
                pos: Tensor::zeros(ctx, &[n, 1, 2])?,
                logits: Tensor::zeros(ctx, &[n, 1, 2])?,
                feat: Tensor::uninit(ctx, &[n, 1, FEATURE])?,
            };
            let q0 = &chunk.features[self.level_of[0]].1;
            self.model.head.forward(
                ctx,
                q0,
                lowres0,
                &chunk.unpinned,
                &argmax,
                0,
                &state.pos,
                &state.logits,
            )?;
            let initial_logits = copy.forward(ctx, &state.logits)?;
            let mut iteration = 0;
            for r in 1..self.resolutions.len() {
                let (rh, rw) = self.resolutions[r];
                let (grids, pooled) = &levels[self.level_of[r]];
                if r > 1 {
                    state.logits = copy.forward(ctx, &initial_logits)?;
                }
                let (hi, lo) = &chunk.features[self.level_of[r]];
                tile_queries(ctx, hi, lo, &state.feat)?;
                let mut pyramid = vec![&grids.hires, &grids.lowres];
                pyramid.extend(pooled.as_ref());
                for _ in 0..cfg.pips_iterations {
                    let mixer_in = Tensor::uninit(ctx, &[n, 1, width])?;
                    self.input.forward(ctx, &state, &pyramid, 0, &mixer_in)?;
                    let res = self.model.mixer.forward_step(
                        ctx,
                        &mixer_in.reshape(&[n, width])?,
                        &chunk.states[iteration],
                    )?;
                    update(
                        ctx,
                        &res,
                        &state,
                        (initial.1 as f32 / rw as f32, initial.0 as f32 / rh as f32),
                    )?;
                    iteration += 1;
                }
            }
            out.set(chunk.first, &download(ctx, &state, scale)?, 1.0, false);
        }
        self.seen += 1;
        Ok(out)
    }
}

/// The grids of `frame` at each resolution of `unique`.
fn frame_levels(
    ctx: &GpuContext,
    model: &Tapir,
    unique: &[(usize, usize)],
    resize: FrameResize,
    frame: &RgbImage,
) -> Result<Vec<Level>, TrackError> {
    let clip = Clip::new(vec![frame.clone()])?;
    let mut levels = Vec::new();
    for &r in unique {
        let grids = model
            .backbone
            .forward(ctx, &clip.upload(ctx, 0..1)?, r, resize)?;
        let pooled = (model.config().pyramid_level() > 0)
            .then(|| pool(ctx, &grids.lowres))
            .transpose()?;
        levels.push((grids, pooled));
    }
    Ok(levels)
}

/// Features of `points` (y, x) in pixels of `frame`: (hires `[n, 128]`,
/// lowres `[n, 256]`) per resolution of `unique`, and the frame's grids.
fn query_features(
    ctx: &GpuContext,
    model: &Tapir,
    unique: &[(usize, usize)],
    resize: FrameResize,
    frame: &RgbImage,
    points: &[[f32; 2]],
) -> Result<(Vec<QueryFeatures>, Vec<Level>), TrackError> {
    let size = (frame.height() as usize, frame.width() as usize);
    let queries: Vec<[f32; 3]> = points.iter().map(|&[y, x]| [0.0, y, x]).collect();
    let levels = frame_levels(ctx, model, unique, resize, frame)?;
    let mut per_level = Vec::new();
    for (grids, _) in &levels {
        let (lo, hi) = grids.sample(ctx, &queries, size)?;
        per_level.push((
            hi.reshape(&[points.len(), 128])?,
            lo.reshape(&[points.len(), 256])?,
        ));
    }
    Ok((per_level, levels))
}
