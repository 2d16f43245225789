//! The initial estimate (tapnet's `tracks_from_cost_volume`): each query's
//! low-resolution feature against every frame's grid, two convolutions to a
//! heatmap whose soft-argmax is the position, and a small conv + MLP branch
//! for the occlusion and expected-distance logits.

use bytemuck::{Pod, Zeroable};

use super::config::TrackError;
use crate::gpu::{GpuContext, GpuError, KernelSpec, Result, Shader, Tensor, Weights};
use crate::ops::elementwise::check_u32;
use crate::ops::layout::{narrow, scatter};
use crate::ops::{grid_1d, launch, Activation, Conv2d, HostTensor, Matmul, Mean, Unary};

/// `shaders/track/cost_volume.wgsl`.
pub static SHADER: Shader = Shader {
    name: "track/cost_volume.wgsl",
    source: include_str!("../../shaders/track/cost_volume.wgsl"),
};

const WG: u32 = 64;

/// Hidden channels of the first heatmap conv; the pass size keeps this
/// activation (`images · 16 · h · w` floats) under a quarter of the binding limit.
const HIDDEN: usize = 16;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ArgmaxParams {
    queries: u32,
    frames: u32,
    frame0: u32,
    total_frames: u32,
    h: u32,
    w: u32,
    temperature: f32,
    threshold: f32,
    scale_x: f32,
    scale_y: f32,
    _pad: [u32; 2],
}

pub(crate) fn uniform_layouts() -> Vec<(&'static Shader, &'static str, usize)> {
    vec![(&SHADER, "soft_argmax", size_of::<ArgmaxParams>())]
}

/// Soft-argmax of heatmaps `[queries, frames, h, w]` (logits before the
/// temperature) as tapnet computes it: softmax of `logits · temperature`,
/// then the probability-weighted mean of the cell centres within
/// `threshold` cells of the hard argmax, scaled to output pixels. A query's
/// own frame (`round(t)`) gets the query's position instead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftArgmax {
    /// Softmax temperature (tapnet torch: 20).
    pub temperature: f32,
    /// Window radius in cells (tapnet: 5).
    pub threshold: f32,
    /// Output pixels per cell (x, y).
    pub scale: (f32, f32),
}

impl SoftArgmax {
    fn params(
        &self,
        heat: &[usize],
        queries: &[usize],
        points: &[usize],
        frame0: usize,
    ) -> Result<ArgmaxParams> {
        let (&[n, f, h, w], &[qn, 3], &[pn, total, 2]) = (heat, queries, points) else {
            return Err(GpuError::shape(
                "soft_argmax",
                format!("expects heatmaps [N,F,H,W], queries [N,3], points [N,T,2]; got {heat:?}, {queries:?}, {points:?}"),
            ));
        };
        if qn != n || pn != n || frame0 + f > total {
            return Err(GpuError::shape(
                "soft_argmax",
                format!(
                    "heatmaps {heat:?} at frame {frame0}, queries {queries:?}, points {points:?}"
                ),
            ));
        }
        check_u32("soft_argmax", n * total * 2)?;
        check_u32("soft_argmax", n * f * h * w)?;
        Ok(ArgmaxParams {
            queries: n as u32,
            frames: f as u32,
            frame0: frame0 as u32,
            total_frames: total as u32,
            h: h as u32,
            w: w as u32,
            temperature: self.temperature,
            threshold: self.threshold,
            scale_x: self.scale.0,
            scale_y: self.scale.1,
            _pad: [0; 2],
        })
    }

    /// Writes frames `frame0 ..` of `points` `[N, T, 2]` (x, y) from heatmaps
    /// `[N, F, H, W]`, with `queries` `[N, 3]` (t, y, x) in output pixels.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        heat: &Tensor,
        queries: &Tensor,
        points: &Tensor,
        frame0: usize,
    ) -> Result<()> {
        let p = self.params(heat.shape(), queries.shape(), points.shape(), frame0)?;
        let images = (p.queries * p.frames) as usize;
        let spec = KernelSpec::new(&SHADER, "soft_argmax").with("WG", WG);
        launch(
            ctx,
            &spec,
            &p,
            &[heat, queries, points],
            grid_1d(ctx, images * WG as usize, WG),
        )
    }

    /// CPU reference (f64), the same update of `points`.
    pub fn reference(
        &self,
        heat: &HostTensor,
        queries: &HostTensor,
        points: &mut HostTensor,
        frame0: usize,
    ) {
        let p = self
            .params(&heat.shape, &queries.shape, &points.shape, frame0)
            .expect("valid shapes");
        let (f, h, w, total) = (
            p.frames as usize,
            p.h as usize,
            p.w as usize,
            p.total_frames as usize,
        );
        for (image, cells) in heat.data.chunks(h * w).enumerate() {
            let (q, t) = (image / f, frame0 + image % f);
            let v: Vec<f64> = cells
                .iter()
                .map(|&x| x as f64 * self.temperature as f64)
                .collect();
            let am = (0..v.len()).fold(0, |b, i| if v[i] > v[b] { i } else { b });
            let centre = |i: usize| ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let (ax, ay) = centre(am);
            let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
            for (i, &vi) in v.iter().enumerate() {
                let (cx, cy) = centre(i);
                let d2 = (cx - ax).powi(2) + (cy - ay).powi(2);
                if d2 < (self.threshold as f64).powi(2) {
                    let e = (vi - v[am]).exp();
                    sx += e * cx;
                    sy += e * cy;
                    sw += e;
                }
            }
            let qt = &queries.data[3 * q..3 * q + 3];
            let xy = if (qt[0] as f64).round_ties_even() == t as f64 {
                (qt[2] as f64, qt[1] as f64)
            } else {
                (
                    sx / sw.max(1e-12) * self.scale.0 as f64,
                    sy / sw.max(1e-12) * self.scale.1 as f64,
                )
            };
            let o = 2 * (q * total + t);
            points.data[o] = xy.0 as f32;
            points.data[o + 1] = xy.1 as f32;
        }
    }
}

/// The cost-volume head's weights on the GPU.
pub struct CostVolumeHead {
    hid1: (Tensor, Tensor),
    hid2: (Tensor, Tensor),
    hid3: (Tensor, Tensor),
    hid4: (Tensor, Tensor),
    occ_out: (Tensor, Tensor),
}

impl CostVolumeHead {
    /// Uploads `torch_cost_volume_track_mods.*`.
    pub fn load(ctx: &GpuContext, weights: &Weights) -> std::result::Result<Self, TrackError> {
        let wb = |name: &str, w: &[usize]| -> std::result::Result<(Tensor, Tensor), TrackError> {
            let p = format!("torch_cost_volume_track_mods.{name}");
            Ok((
                weights.tensor(ctx, &format!("{p}.weight"), w)?,
                weights.tensor(ctx, &format!("{p}.bias"), &[w[0]])?,
            ))
        };
        Ok(Self {
            hid1: wb("hid1", &[HIDDEN, 1, 3, 3])?,
            hid2: wb("hid2", &[1, HIDDEN, 3, 3])?,
            hid3: wb("hid3", &[32, HIDDEN, 3, 3])?,
            hid4: wb("hid4", &[16, 32])?,
            occ_out: wb("occ_out", &[2, 16])?,
        })
    }

    /// The estimate for the frames of one grid slab: `query_features`
    /// `[N, C]`, `grid` `[F, h, w, C]` holding frames `frame0 ..`,
    /// `queries` `[N, 3]` (t, y, x) in initial-resolution pixels. Writes those
    /// frames of `points` `[N, T, 2]` (initial-resolution pixels) and
    /// `logits` `[N, T, 2]` (occlusion, expected distance).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        ctx: &GpuContext,
        query_features: &Tensor,
        grid: &Tensor,
        queries: &Tensor,
        argmax: &SoftArgmax,
        frame0: usize,
        points: &Tensor,
        logits: &Tensor,
    ) -> Result<()> {
        let (&[f, gh, gw, c], n) = (grid.shape(), query_features.dim(0)) else {
            return Err(GpuError::shape(
                "cost volume",
                format!("grid {:?}", grid.shape()),
            ));
        };
        let total = points.dim(1);
        // [N, C] x [F·h·w, C]^T: every query's correlation with every cell.
        let cost = Matmul::linear().forward(
            ctx,
            query_features,
            &grid.reshape(&[f * gh * gw, c])?,
            None,
        )?;
        let cost = cost.reshape(&[n, f, gh, gw])?;
        let per_image = (HIDDEN * gh * gw * 4) as u64;
        let pass = ((ctx.max_binding_bytes() / 4 / per_image) as usize / n.max(1)).clamp(1, f);
        let relu = Unary::act(Activation::Relu);
        for f0 in (0..f).step_by(pass) {
            let fp = pass.min(f - f0);
            let images = n * fp;
            let cv = if fp == f {
                cost.clone()
            } else {
                narrow(ctx, &cost, 1, f0, fp)?
            };
            let cv = cv.reshape(&[images, 1, gh, gw])?;
            let h = relu.forward(
                ctx,
                &Conv2d::new(1, 1).forward_direct(ctx, &cv, &self.hid1.0, Some(&self.hid1.1))?,
            )?;
            let heat =
                Conv2d::new(1, 1).forward_direct(ctx, &h, &self.hid2.0, Some(&self.hid2.1))?;
            argmax.forward(
                ctx,
                &heat.reshape(&[n, fp, gh, gw])?,
                queries,
                points,
                frame0 + f0,
            )?;
            // torch pads (0, 2, 0, 2) before the stride-2 conv.
            let down = Conv2d {
                stride: (2, 2),
                padding: (0, 2, 0, 2),
                groups: 1,
            };
            let o = relu.forward(
                ctx,
                &down.forward_direct(ctx, &h, &self.hid3.0, Some(&self.hid3.1))?,
            )?;
            let s = o.shape().to_vec();
            let pooled =
                Mean { axis: 2 }.forward(ctx, &o.reshape(&[images, s[1], s[2] * s[3]])?)?;
            let hidden = Matmul {
                act: Activation::Relu,
                ..Matmul::linear()
            }
            .forward(ctx, &pooled, &self.hid4.0, Some(&self.hid4.1))?;
            let out =
                Matmul::linear().forward(ctx, &hidden, &self.occ_out.0, Some(&self.occ_out.1))?;
            scatter(
                ctx,
                &out,
                logits,
                &[n, fp, 2],
                &[2 * total, 2, 1],
                2 * (frame0 + f0),
            )?;
        }
        Ok(())
    }
}
