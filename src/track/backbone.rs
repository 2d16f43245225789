//! The per-frame feature extractor: tapnet's pre-activation ResNet
//! (instance norm, JAX "SAME" padding reproduced), BootsTAPIR's extra conv
//! blocks on the low-resolution grid, and L2-normalised feature grids.

use super::config::{TapirConfig, TapirVariant, TrackError};
use crate::gpu::{GpuContext, Result as GpuResult, Tensor, Weights};
use crate::ops::{
    Activation, Binary, BinaryOp, Conv2d, GridPadding, InstanceNorm, L2Normalize, LayerNorm,
    Permute, Resize, SamplePoints, Unary,
};

/// How frames are brought to a feature resolution other than their own.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FrameResize {
    /// `jax.image.resize(method="bilinear")`, antialiased when shrinking: the
    /// JAX model the checkpoints were trained with.
    #[default]
    Jax,
    /// tapnet torch's `F.interpolate(mode="bilinear")`, which does not
    /// antialias: differs from JAX wherever a side shrinks (a 320-wide video
    /// going to 256). Only for reproducing the torch code.
    Torch,
}

struct Block {
    stride: usize,
    projection: Option<Tensor>,
    norm0: (Tensor, Tensor),
    conv0: Tensor,
    norm1: (Tensor, Tensor),
    conv1: Tensor,
}

struct ExtraBlock {
    norm: (Tensor, Tensor),
    conv: (Tensor, Tensor),
    conv1: (Tensor, Tensor),
}

/// Feature grids of a batch of frames, channels last as tapnet keeps them.
pub struct FeatureGrids {
    /// `[F, H/8, W/8, 256]`, unit length along channels.
    pub lowres: Tensor,
    /// `[F, H/4, W/4, 128]`, unit length along channels.
    pub hires: Tensor,
}

/// ResNet (+ extra convs) with its weights on the GPU.
pub struct Backbone {
    initial_conv: Tensor,
    blocks: Vec<Block>,
    /// Index of the block whose output is the hires grid (end of group 1).
    hires_block: usize,
    extra: Vec<ExtraBlock>,
}

const STRIDES: [usize; 4] = [1, 2, 2, 1];
const CHANNELS: [usize; 4] = [64, 128, 256, 256];

impl Backbone {
    /// Uploads the backbone of a checkpoint already checked by [`TapirConfig::check`].
    pub fn load(
        ctx: &GpuContext,
        weights: &Weights,
        config: &TapirConfig,
    ) -> Result<Self, TrackError> {
        let t = |name: &str, shape: &[usize]| weights.tensor(ctx, name, shape);
        let initial_conv = t("resnet_torch.initial_conv.weight", &[64, 3, 7, 7])?;
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (g, (&cout, &stride)) in CHANNELS.iter().zip(&STRIDES).enumerate() {
            for b in 0..config.blocks_per_group[g] {
                let p = format!("resnet_torch.block_groups.{g}.blocks.{b}");
                let bin = if b == 0 { cin } else { cout };
                let norm = |n: usize, c: usize| -> Result<(Tensor, Tensor), TrackError> {
                    Ok((
                        t(&format!("{p}.bn_{n}.weight"), &[c])?,
                        t(&format!("{p}.bn_{n}.bias"), &[c])?,
                    ))
                };
                blocks.push(Block {
                    stride: if b == 0 { stride } else { 1 },
                    projection: (b == 0)
                        .then(|| t(&format!("{p}.proj_conv.weight"), &[cout, bin, 1, 1]))
                        .transpose()?,
                    norm0: norm(0, bin)?,
                    conv0: t(&format!("{p}.conv_0.weight"), &[cout, bin, 3, 3])?,
                    norm1: norm(1, cout)?,
                    conv1: t(&format!("{p}.conv_1.weight"), &[cout, cout, 3, 3])?,
                });
            }
            cin = cout;
        }
        let mut extra = Vec::new();
        if config.variant == TapirVariant::BootsTapir {
            for i in 0..5 {
                let p = format!("extra_convs.blocks.{i}");
                let wb = |name: &str, w: &[usize]| -> Result<(Tensor, Tensor), TrackError> {
                    Ok((
                        t(&format!("{p}.{name}.weight"), w)?,
                        t(&format!("{p}.{name}.bias"), &[w[0]])?,
                    ))
                };
                extra.push(ExtraBlock {
                    norm: wb("layer_norm", &[256])?,
                    conv: wb("conv", &[1024, 256, 3, 3])?,
                    conv1: wb("conv_1", &[256, 1024, 3, 3])?,
                });
            }
        }
        Ok(Self {
            initial_conv,
            blocks,
            hires_block: config.blocks_per_group[0] + config.blocks_per_group[1] - 1,
            extra,
        })
    }

    /// Feature grids of frames `[F, 3, H, W]` in [-1, 1], computed at
    /// `resolution` (resized first by `resize` when it differs; both sides
    /// multiples of 8).
    pub fn forward(
        &self,
        ctx: &GpuContext,
        frames: &Tensor,
        resolution: (usize, usize),
        resize: FrameResize,
    ) -> GpuResult<FeatureGrids> {
        let s = frames.shape();
        let x = if (s[2], s[3]) == resolution {
            frames.clone()
        } else {
            match resize {
                FrameResize::Jax => Resize::antialiased(resolution),
                FrameResize::Torch => Resize::bilinear(resolution, false),
            }
            .forward(ctx, frames)?
        };
        // JAX SAME padding of the 7x7 stride-2 conv: (top 2, bottom 4, left 2, right 4).
        let conv = Conv2d {
            stride: (2, 2),
            padding: (2, 4, 2, 4),
            groups: 1,
        };
        let mut x = conv.forward(ctx, &x, &self.initial_conv, None)?;
        let mut hires = None;
        for (i, b) in self.blocks.iter().enumerate() {
            x = block(ctx, &x, b)?;
            if i == self.hires_block {
                hires = Some(x.clone());
            }
        }
        let mut lowres = channels_last(ctx, &x)?;
        for e in &self.extra {
            lowres = extra_block(ctx, &lowres, e)?;
        }
        let unit = L2Normalize { axis: 3, eps: 1e-6 };
        let hires = channels_last(ctx, &hires.expect("four block groups"))?;
        Ok(FeatureGrids {
            lowres: unit.forward(ctx, &lowres)?,
            hires: unit.forward(ctx, &hires)?,
        })
    }
}

impl FeatureGrids {
    /// Features at query points `(t, y, x)` in pixels of a `video` (height,
    /// width) frame, as tapnet's `get_query_features` samples them: trilinear
    /// with border padding at grid-cell coordinates `y · h / H − ½`,
    /// `x · w / W − ½` and frame `t`. Returns (lowres `[1, N, 256]`,
    /// hires `[1, N, 128]`).
    pub fn sample(
        &self,
        ctx: &GpuContext,
        queries: &[[f32; 3]],
        video: (usize, usize),
    ) -> GpuResult<(Tensor, Tensor)> {
        let at = |grid: &Tensor| -> GpuResult<Tensor> {
            let s = grid.shape().to_vec();
            let (gh, gw) = (s[1] as f32, s[2] as f32);
            let pts: Vec<f32> = queries
                .iter()
                .flat_map(|&[t, y, x]| {
                    [
                        t,
                        y * gh / video.0 as f32 - 0.5,
                        x * gw / video.1 as f32 - 0.5,
                    ]
                })
                .collect();
            let pts = Tensor::from_slice(ctx, &pts, &[1, queries.len(), 3])?;
            let volume = grid.reshape(&[1, s[0], s[1], s[2], s[3]])?;
            SamplePoints {
                padding: GridPadding::Border,
            }
            .forward(ctx, &volume, &pts)
        };
        Ok((at(&self.lowres)?, at(&self.hires)?))
    }
}

fn channels_last(ctx: &GpuContext, x: &Tensor) -> GpuResult<Tensor> {
    Permute {
        perm: vec![0, 2, 3, 1],
    }
    .forward(ctx, x)
}

fn channels_first(ctx: &GpuContext, x: &Tensor) -> GpuResult<Tensor> {
    Permute {
        perm: vec![0, 3, 1, 2],
    }
    .forward(ctx, x)
}

/// tapnet's BlockV2: x = relu(norm0(in)); shortcut = proj(x) or in;
/// conv0 (stride, SAME padding); relu(norm1); conv1; + shortcut.
fn block(ctx: &GpuContext, input: &Tensor, b: &Block) -> GpuResult<Tensor> {
    let relu = Unary::act(Activation::Relu);
    let norm = InstanceNorm { eps: 1e-5 };
    let x = relu.forward(
        ctx,
        &norm.forward(ctx, input, Some((&b.norm0.0, &b.norm0.1)))?,
    )?;
    let shortcut = match &b.projection {
        Some(w) => Conv2d::new(b.stride, 0).forward(ctx, &x, w, None)?,
        None => input.clone(),
    };
    let conv0 = match b.stride {
        1 => Conv2d::new(1, 1),
        // SAME padding for stride 2: nothing before, 2 after (tapnet pads (0, 2, 0, 2)).
        _ => Conv2d {
            stride: (2, 2),
            padding: (0, 2, 0, 2),
            groups: 1,
        },
    };
    let x = conv0.forward(ctx, &x, &b.conv0, None)?;
    let x = relu.forward(ctx, &norm.forward(ctx, &x, Some((&b.norm1.0, &b.norm1.1)))?)?;
    let x = Conv2d::new(1, 1).forward(ctx, &x, &b.conv1, None)?;
    Binary::new(BinaryOp::Add).forward(ctx, &x, &shortcut)
}

/// BootsTAPIR's extra block on channels-last features: y = LN(x);
/// y + conv_1(gelu_tanh(conv(y))).
fn extra_block(ctx: &GpuContext, x: &Tensor, e: &ExtraBlock) -> GpuResult<Tensor> {
    let y = LayerNorm { eps: 1e-5 }.forward(ctx, x, &e.norm.0, Some(&e.norm.1))?;
    let img = channels_first(ctx, &y)?;
    let h = Conv2d::new(1, 1).forward(ctx, &img, &e.conv.0, Some(&e.conv.1))?;
    let h = Unary::act(Activation::GeluTanh).forward(ctx, &h)?;
    let h = Conv2d::new(1, 1).forward(ctx, &h, &e.conv1.0, Some(&e.conv1.1))?;
    Binary::new(BinaryOp::Add).forward(ctx, &y, &channels_last(ctx, &h)?)
}
