//! The initial estimate (tapnet's `tracks_from_cost_volume`): each query's
//! low-resolution feature against every frame's grid, two convolutions to a
//! heatmap whose soft-argmax is the position, and a small conv + MLP branch
//! for the occlusion and expected-distance logits.

use bytemuck::{Pod, Zeroable};

use super::config::TrackError;
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor, Weights};
use crate::ops::elementwise::check_u32;
use crate::ops::{grid_1d, launch, Activation, Conv2d, HostTensor, Matmul, Mean, Unary};

/// `shaders/track/cost_volume.wgsl`.
pub static SHADER: Shader = crate::shader!("track/cost_volume.wgsl");

const WG: u32 = 64;

/// Hidden channels of the first heatmap conv.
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

crate::kernel_entry!(static SOFT_ARGMAX: ArgmaxParams = SHADER, "soft_argmax";);
crate::kernel_entry!(static HEAD_TILE: HeadParams = SHADER, "head_tile";);
crate::kernel_entry!(static OCCLUSION_HEAD: MlpParams = SHADER, "occlusion_head";);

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
        let spec = SOFT_ARGMAX.kernel().with("WG", WG);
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

/// The head's convolutions and MLP, packed as `shaders/track/cost_volume.wgsl`
/// reads them, with host copies for the CPU reference.
pub struct CostVolumeHead {
    convs: Tensor,
    mlp: Tensor,
    host: Vec<(Vec<usize>, Vec<f32>)>,
}

/// `torch_cost_volume_track_mods` tensors in packing order: (name, shape).
fn head_tensors() -> [(&'static str, Vec<usize>); 10] {
    [
        ("hid1.weight", vec![HIDDEN, 1, 3, 3]),
        ("hid1.bias", vec![HIDDEN]),
        ("hid2.weight", vec![1, HIDDEN, 3, 3]),
        ("hid2.bias", vec![1]),
        ("hid3.weight", vec![32, HIDDEN, 3, 3]),
        ("hid3.bias", vec![32]),
        ("hid4.weight", vec![16, 32]),
        ("hid4.bias", vec![16]),
        ("occ_out.weight", vec![2, 16]),
        ("occ_out.bias", vec![2]),
    ]
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct HeadParams {
    images: u32,
    h: u32,
    w: u32,
    tiles_x: u32,
    tiles_y: u32,
    oh: u32,
    ow: u32,
    _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MlpParams {
    queries: u32,
    frames: u32,
    frame0: u32,
    total_frames: u32,
    tiles: u32,
    inv_cells: f32,
    _pad: [u32; 2],
}

/// Tile side of `head_tile`.
const TILE: usize = 16;

impl CostVolumeHead {
    /// Uploads `torch_cost_volume_track_mods.*`.
    pub fn load(ctx: &GpuContext, weights: &Weights) -> std::result::Result<Self, TrackError> {
        let host = head_tensors()
            .into_iter()
            .map(|(name, shape)| {
                let v = weights.host(&format!("torch_cost_volume_track_mods.{name}"), &shape)?;
                Ok((shape, v))
            })
            .collect::<std::result::Result<Vec<_>, TrackError>>()?;
        let pack = |r: std::ops::Range<usize>| -> Result<Tensor> {
            let v: Vec<f32> = host[r]
                .iter()
                .flat_map(|(_, v)| v.iter().copied())
                .collect();
            Tensor::from_slice(ctx, &v, &[v.len()])
        };
        Ok(Self {
            convs: pack(0..6)?,
            mlp: pack(6..10)?,
            host,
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
        if logits.shape() != points.shape() || frame0 + f > total {
            return Err(GpuError::shape(
                "cost volume",
                format!(
                    "points {:?}, logits {:?}, frames {frame0}+{f}",
                    points.shape(),
                    logits.shape()
                ),
            ));
        }
        // [N, C] x [F·h·w, C]^T: every query's correlation with every cell.
        let cost = Matmul::linear().forward(
            ctx,
            query_features,
            &grid.reshape(&[f * gh * gw, c])?,
            None,
        )?;
        let (heat, sums, tiles, (oh, ow)) = self.convolve(ctx, &cost, n * f, gh, gw)?;
        argmax.forward(
            ctx,
            &heat.reshape(&[n, f, gh, gw])?,
            queries,
            points,
            frame0,
        )?;
        let p = MlpParams {
            queries: n as u32,
            frames: f as u32,
            frame0: frame0 as u32,
            total_frames: total as u32,
            tiles: tiles as u32,
            inv_cells: 1.0 / (oh * ow) as f32,
            _pad: [0; 2],
        };
        let spec = OCCLUSION_HEAD.kernel().with("WG", WG);
        launch(
            ctx,
            &spec,
            &p,
            &[&sums, &self.mlp, logits],
            grid_1d(ctx, n * f, WG),
        )
    }

    /// hid1, hid2 and hid3 over `images` heatmaps of `cost`: returns the
    /// heatmap logits `[images, h·w]`, hid3's per-tile channel sums, the tile
    /// count and hid3's output size.
    fn convolve(
        &self,
        ctx: &GpuContext,
        cost: &Tensor,
        images: usize,
        h: usize,
        w: usize,
    ) -> Result<(Tensor, Tensor, usize, (usize, usize))> {
        let (tiles_y, tiles_x) = (h.div_ceil(TILE), w.div_ceil(TILE));
        let tiles = tiles_x * tiles_y;
        let (oh, ow) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
        check_u32("cost volume head", images * tiles * 256)?;
        let heat = Tensor::uninit(ctx, &[images, h * w])?;
        let sums = Tensor::uninit(ctx, &[images, tiles, 32])?;
        let p = HeadParams {
            images: images as u32,
            h: h as u32,
            w: w as u32,
            tiles_x: tiles_x as u32,
            tiles_y: tiles_y as u32,
            oh: oh as u32,
            ow: ow as u32,
            _pad: 0,
        };
        let spec = HEAD_TILE.kernel();
        launch(
            ctx,
            &spec,
            &p,
            &[cost, &self.convs, &heat, &sums],
            grid_1d(ctx, images * tiles * 256, 256),
        )?;
        Ok((heat, sums, tiles, (oh, ow)))
    }

    /// GPU heatmap logits `[images, h, w]` and (occlusion, expected distance)
    /// `[images, 2]` of cost volumes `[images, h, w]`, for tests.
    pub fn forward_maps(&self, ctx: &GpuContext, cost: &Tensor) -> Result<(Tensor, Tensor)> {
        let &[images, h, w] = cost.shape() else {
            return Err(GpuError::shape(
                "cost volume head",
                format!("{:?}", cost.shape()),
            ));
        };
        let (heat, sums, tiles, (oh, ow)) = self.convolve(ctx, cost, images, h, w)?;
        let logits = Tensor::uninit(ctx, &[images, 1, 2])?;
        let p = MlpParams {
            queries: images as u32,
            frames: 1,
            frame0: 0,
            total_frames: 1,
            tiles: tiles as u32,
            inv_cells: 1.0 / (oh * ow) as f32,
            _pad: [0; 2],
        };
        let spec = OCCLUSION_HEAD.kernel().with("WG", WG);
        launch(
            ctx,
            &spec,
            &p,
            &[&sums, &self.mlp, &logits],
            grid_1d(ctx, images, WG),
        )?;
        Ok((
            heat.reshape(&[images, h, w])?,
            logits.reshape(&[images, 2])?,
        ))
    }

    /// CPU reference of [`CostVolumeHead::forward_maps`], with the generic
    /// ops' references in tapnet's order: relu(hid1), hid2; pad (0, 2, 0, 2),
    /// relu(hid3), spatial mean, relu(hid4), occ_out.
    pub fn reference(&self, cost: &HostTensor) -> (HostTensor, HostTensor) {
        let &[images, h, w] = cost.shape.as_slice() else {
            panic!("cost volumes [images, h, w]");
        };
        let t = |i: usize| HostTensor::new(&self.host[i].0, self.host[i].1.clone());
        let relu = Unary::act(Activation::Relu);
        let x = HostTensor::new(&[images, 1, h, w], cost.data.clone());
        let hid = relu.reference(&Conv2d::new(1, 1).reference(&x, &t(0), Some(&t(1))));
        let heat = Conv2d::new(1, 1).reference(&hid, &t(2), Some(&t(3)));
        let down = Conv2d {
            stride: (2, 2),
            padding: (0, 2, 0, 2),
            groups: 1,
        };
        let o = relu.reference(&down.reference(&hid, &t(4), Some(&t(5))));
        let s = o.shape.clone();
        let mean =
            Mean { axis: 2 }.reference(&HostTensor::new(&[images, s[1], s[2] * s[3]], o.data));
        let hidden = relu.reference(&Matmul::linear().reference(&mean, &t(6), Some(&t(7))));
        let out = Matmul::linear().reference(&hidden, &t(8), Some(&t(9)));
        (HostTensor::new(&[images, h, w], heat.data), out)
    }
}
