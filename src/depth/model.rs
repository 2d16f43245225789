//! The Depth-Anything network on the engine's ops: DINOv2 encoder, DPT
//! reassemble + fusion neck, and the depth head, as transformers'
//! `DepthAnythingForDepthEstimation` computes it.

use std::cell::RefCell;
use std::collections::HashMap;

use super::config::{DepthConfig, DepthKind};
use super::naming::{BlockTensor, Naming};
use super::DepthError;
use crate::gpu::{GpuContext, Result as GpuResult, Tensor, WeightError, Weights};
use crate::ops::{
    self, Activation, Attention, Binary, BinaryOp, Concat, Conv2d, ConvTranspose2d, LayerNorm,
    Matmul, Permute, Resize, Unary,
};

/// How the 37x37 position embeddings are resized for other patch grids.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PosInterpolation {
    /// `interpolate(size=(h, w), mode="bicubic")`: transformers since v4.45.
    Size,
    /// `interpolate(scale_factor=((h + 0.1) / 37, (w + 0.1) / 37))`: the
    /// original DINOv2 / Depth-Anything code. On non-518 inputs the two differ
    /// by several percent of the embedding's spread.
    ScaleFactor,
}

/// A linear or conv layer's parameters on the GPU.
struct Wb {
    w: Tensor,
    b: Option<Tensor>,
}

struct Block {
    norm1: Wb,
    qkv: Wb,
    out: Wb,
    norm2: Wb,
    fc1: Wb,
    fc2: Wb,
}

enum Resample {
    Up(Wb, usize),
    Down(Wb),
    Identity,
}

struct Reassemble {
    project: Wb,
    resize: Resample,
    conv: Tensor,
}

struct Fusion {
    projection: Wb,
    /// residual units 1 and 2, each (conv1, conv2).
    units: [[Wb; 2]; 2],
}

/// Intermediate results of one forward pass, for parity tests and debugging.
pub struct Stages {
    /// Tokens after patch + position embedding, `[1, 1 + N, D]`.
    pub embeddings: Tensor,
    /// Tapped hidden states after the final LayerNorm, `[1, 1 + N, D]` each.
    pub features: Vec<Tensor>,
    /// Reassembled maps `[1, Ci, h_i, w_i]`.
    pub reassembled: Vec<Tensor>,
    /// Fusion outputs, deepest first, `[1, F, h, w]`.
    pub fused: Vec<Tensor>,
    /// The prediction `[1, H, W]` at the network's input size.
    pub depth: Tensor,
}

/// Depth-Anything with its weights on the GPU, ready for any input size that
/// is a multiple of 14.
pub struct DepthModel {
    config: DepthConfig,
    naming: Naming,
    pos_interpolation: PosInterpolation,
    grid: usize,
    /// CLS token plus its position embedding, `[1, 1, D]`.
    cls: Tensor,
    /// Patch position embeddings as an image `[1, D, G, G]`.
    pos: Tensor,
    /// Interpolated patch position embeddings `[1, N, D]` per patch grid.
    pos_cache: RefCell<HashMap<(usize, usize), Tensor>>,
    patch: Wb,
    blocks: Vec<Block>,
    norm: Wb,
    reassemble: Vec<Reassemble>,
    fusion: Vec<Fusion>,
    head: [Wb; 3],
}

/// Reads named tensors with their expected shapes and uploads them.
struct Loader<'a> {
    ctx: &'a GpuContext,
    weights: &'a Weights,
}

impl Loader<'_> {
    fn host(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightError> {
        self.weights.host(name, shape)
    }

    fn upload(&self, data: &[f32], shape: &[usize], name: &str) -> Result<Tensor, WeightError> {
        Ok(Tensor::from_slice_unpooled(self.ctx, data, shape, name)?)
    }

    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Tensor, WeightError> {
        self.weights.tensor(self.ctx, name, shape)
    }

    /// `prefix.weight` of `shape` and `prefix.bias` of `[shape[0]]`.
    fn wb(&self, prefix: &str, shape: &[usize]) -> Result<Wb, WeightError> {
        Ok(Wb {
            w: self.tensor(&format!("{prefix}.weight"), shape)?,
            b: Some(self.tensor(&format!("{prefix}.bias"), &[shape[0]])?),
        })
    }

    /// A linear layer whose output is multiplied per channel by `scale`
    /// (LayerScale folded into the weights: ls * (W x + b)).
    fn scaled_linear(
        &self,
        prefix: &str,
        shape: &[usize],
        scale: &[f32],
    ) -> Result<Wb, WeightError> {
        let (wn, bn) = (format!("{prefix}.weight"), format!("{prefix}.bias"));
        let mut w = self.host(&wn, shape)?;
        let mut b = self.host(&bn, &[shape[0]])?;
        let cols = shape[1];
        for (r, s) in scale.iter().enumerate() {
            w[r * cols..(r + 1) * cols].iter_mut().for_each(|x| *x *= s);
            b[r] *= s;
        }
        Ok(Wb {
            w: self.upload(&w, shape, &wn)?,
            b: Some(self.upload(&b, &[shape[0]], &bn)?),
        })
    }
}

impl DepthModel {
    /// Checks every tensor of `weights` against `config` (names, shapes, no
    /// unexpected extras) and uploads them.
    pub fn load(
        ctx: &GpuContext,
        weights: &Weights,
        config: DepthConfig,
        pos_interpolation: Option<PosInterpolation>,
    ) -> Result<Self, DepthError> {
        let naming = Naming::detect(weights)?;
        let d = config.hidden;
        let pos_shape = weights.shape_of(&naming.pos()).unwrap_or_default();
        let pos_tokens = pos_shape.get(1).copied().unwrap_or(0);
        let grid = ((pos_tokens.max(1) - 1) as f64).sqrt().round() as usize;
        if pos_shape.len() != 3 || grid * grid + 1 != pos_tokens {
            return Err(DepthError::Config {
                path: weights.path().to_path_buf(),
                msg: format!(
                    "'{}' has shape {pos_shape:?}, expected [1, 1 + G*G, {d}]",
                    naming.pos()
                ),
            });
        }
        check_tensors(weights, &config.tensors(naming, pos_tokens))?;
        let l = Loader { ctx, weights };
        let pos_all = l.host(&naming.pos(), &[1, pos_tokens, d])?;
        let mut cls = l.host(&naming.cls(), &[1, 1, d])?;
        cls.iter_mut().zip(&pos_all[..d]).for_each(|(c, p)| *c += p);
        // [G*G, D] -> [D, G, G] so the bicubic resize sees an image per channel.
        let g2 = grid * grid;
        let mut pos_img = vec![0f32; d * g2];
        for t in 0..g2 {
            for c in 0..d {
                pos_img[c * g2 + t] = pos_all[(1 + t) * d + c];
            }
        }
        let patch = Wb {
            w: l.tensor(&naming.patch_weight(), &[d, 3, config.patch, config.patch])?,
            b: Some(l.tensor(&naming.patch_bias(), &[d])?),
        };
        let blocks = (0..config.layers)
            .map(|i| load_block(&l, naming, &config, i))
            .collect::<Result<Vec<_>, _>>()?;
        let norm = l.wb(&naming.final_norm(), &[d])?;
        let f = config.fusion_hidden;
        let reassemble = config
            .neck_hidden_sizes
            .iter()
            .zip(&config.reassemble_factors)
            .enumerate()
            .map(|(i, (&ci, &factor))| {
                let project = l.wb(&naming.project(i), &[ci, d, 1, 1])?;
                let project = Wb {
                    w: project.w.reshape(&[ci, d])?,
                    b: project.b,
                };
                let resize = if factor > 1.0 {
                    let k = factor as usize;
                    Resample::Up(l.wb(&naming.resize(i), &[ci, ci, k, k])?, k)
                } else if factor < 1.0 {
                    Resample::Down(l.wb(&naming.resize(i), &[ci, ci, 3, 3])?)
                } else {
                    Resample::Identity
                };
                let conv = l.tensor(&naming.neck_conv(i), &[f, ci, 3, 3])?;
                Ok(Reassemble {
                    project,
                    resize,
                    conv,
                })
            })
            .collect::<Result<Vec<_>, WeightError>>()?;
        let stages = reassemble.len();
        let fusion = (0..stages)
            .map(|j| {
                let conv = |unit, c| l.wb(&naming.fusion_conv(j, stages, unit, c), &[f, f, 3, 3]);
                Ok(Fusion {
                    projection: l.wb(&naming.fusion_projection(j, stages), &[f, f, 1, 1])?,
                    units: [[conv(1, 1)?, conv(1, 2)?], [conv(2, 1)?, conv(2, 2)?]],
                })
            })
            .collect::<Result<Vec<_>, WeightError>>()?;
        let head = [
            l.wb(&naming.head(1), &[f / 2, f, 3, 3])?,
            l.wb(&naming.head(2), &[config.head_hidden, f / 2, 3, 3])?,
            l.wb(&naming.head(3), &[1, config.head_hidden, 1, 1])?,
        ];
        let pos_interpolation = pos_interpolation.unwrap_or(match naming {
            Naming::HuggingFace => PosInterpolation::Size,
            Naming::Original => PosInterpolation::ScaleFactor,
        });
        Ok(Self {
            cls: l.upload(&cls, &[1, 1, d], "cls + pos[0]")?,
            pos: l.upload(&pos_img, &[1, d, grid, grid], "position embeddings")?,
            pos_cache: RefCell::new(HashMap::new()),
            config,
            naming,
            pos_interpolation,
            grid,
            patch,
            blocks,
            norm,
            reassemble,
            fusion,
            head,
        })
    }

    /// The configuration the model was loaded with.
    pub fn config(&self) -> &DepthConfig {
        &self.config
    }

    /// The checkpoint's naming.
    pub fn naming(&self) -> Naming {
        self.naming
    }

    /// Depth for normalised pixels `[1, 3, H, W]` (H, W multiples of 14):
    /// `[1, H, W]`, metres for metric models.
    pub fn forward(&self, ctx: &GpuContext, pixels: &Tensor) -> Result<Tensor, DepthError> {
        Ok(self.run(ctx, pixels, false)?.depth)
    }

    /// [`DepthModel::forward`] keeping every stage.
    pub fn forward_stages(&self, ctx: &GpuContext, pixels: &Tensor) -> Result<Stages, DepthError> {
        self.run(ctx, pixels, true)
    }

    fn run(&self, ctx: &GpuContext, pixels: &Tensor, keep: bool) -> Result<Stages, DepthError> {
        let c = &self.config;
        let &[1, 3, h, w] = pixels.shape() else {
            return Err(DepthError::Input(format!(
                "pixels must be [1, 3, H, W], got {:?}",
                pixels.shape()
            )));
        };
        if h % c.patch != 0 || w % c.patch != 0 || h == 0 || w == 0 {
            return Err(DepthError::Input(format!(
                "input {h}x{w} is not a multiple of the patch size {}",
                c.patch
            )));
        }
        let (ph, pw) = (h / c.patch, w / c.patch);
        let n = ph * pw;
        let mut clock = StageClock::new(ctx);

        // Patch embedding: [1, D, ph, pw] -> tokens [1, N, D], plus positions, CLS first.
        let conv =
            Conv2d::new(c.patch, 0).forward(ctx, pixels, &self.patch.w, self.patch.b.as_ref())?;
        let tokens = to_tokens(ctx, &conv)?;
        let tokens = add(ctx, &tokens, &self.positions(ctx, ph, pw)?)?;
        let mut x = Concat { axis: 1 }.forward(ctx, &[&self.cls, &tokens])?;
        let embeddings = x.clone();

        let norm = LayerNorm { eps: c.eps };
        let tap = |x: &Tensor| norm.forward(ctx, x, &self.norm.w, self.norm.b.as_ref());
        let mut taps: HashMap<usize, Tensor> = HashMap::new();
        if c.out_indices.contains(&0) {
            taps.insert(0, tap(&x)?);
        }
        let attention = Attention::new(c.heads);
        let linear = Matmul::linear();
        let gelu = Matmul {
            act: Activation::GeluErf,
            ..Matmul::linear()
        };
        for (i, b) in self.blocks.iter().enumerate() {
            let hid = norm.forward(ctx, &x, &b.norm1.w, b.norm1.b.as_ref())?;
            let qkv = linear.forward(ctx, &hid, &b.qkv.w, b.qkv.b.as_ref())?;
            let a = attention.forward_fused(ctx, &qkv)?;
            let o = linear.forward(ctx, &a, &b.out.w, b.out.b.as_ref())?;
            x = add(ctx, &x, &o)?;
            let hid = norm.forward(ctx, &x, &b.norm2.w, b.norm2.b.as_ref())?;
            let f1 = gelu.forward(ctx, &hid, &b.fc1.w, b.fc1.b.as_ref())?;
            let f2 = linear.forward(ctx, &f1, &b.fc2.w, b.fc2.b.as_ref())?;
            x = add(ctx, &x, &f2)?;
            if c.out_indices.contains(&(i + 1)) {
                taps.insert(i + 1, tap(&x)?);
            }
        }
        let features: Vec<Tensor> = c.out_indices.iter().map(|i| taps[i].clone()).collect();
        clock.mark("encoder")?;

        // Reassemble: drop CLS, 1x1 projection on the tokens, back to an image, resize.
        let mut reassembled = Vec::with_capacity(features.len());
        let mut laterals = Vec::with_capacity(features.len());
        for (f, r) in features.iter().zip(&self.reassemble) {
            let patches = ops::narrow(ctx, f, 1, 1, n)?;
            let p = linear.forward(ctx, &patches, &r.project.w, r.project.b.as_ref())?;
            let ci = p.dim(-1);
            let img = Permute {
                perm: vec![0, 2, 1],
            }
            .forward(ctx, &p)?
            .reshape(&[1, ci, ph, pw])?;
            let img = match &r.resize {
                Resample::Up(wb, k) => {
                    ConvTranspose2d::new(*k).forward(ctx, &img, &wb.w, wb.b.as_ref())?
                }
                Resample::Down(wb) => Conv2d::new(2, 1).forward(ctx, &img, &wb.w, wb.b.as_ref())?,
                Resample::Identity => img,
            };
            laterals.push(Conv2d::new(1, 1).forward(ctx, &img, &r.conv, None)?);
            reassembled.push(img);
        }

        clock.mark("reassemble")?;

        // Fusion, deepest first; each stage upsamples to the next lateral's size.
        let mut fused: Vec<Tensor> = Vec::with_capacity(laterals.len());
        let rev: Vec<&Tensor> = laterals.iter().rev().collect();
        for (j, (lat, stage)) in rev.iter().zip(&self.fusion).enumerate() {
            let mut hid = match fused.last() {
                None => (*lat).clone(),
                Some(prev) => {
                    let residual = if prev.shape() != lat.shape() {
                        let s = prev.shape();
                        Resize::bilinear((s[2], s[3]), false).forward(ctx, lat)?
                    } else {
                        (*lat).clone()
                    };
                    add(ctx, prev, &rcu(ctx, &residual, &stage.units[0])?)?
                }
            };
            hid = rcu(ctx, &hid, &stage.units[1])?;
            let size = match rev.get(j + 1) {
                Some(next) => (next.dim(2), next.dim(3)),
                None => (2 * hid.dim(2), 2 * hid.dim(3)),
            };
            let up = Resize::bilinear(size, true).forward(ctx, &hid)?;
            let out = Conv2d::new(1, 0).forward(
                ctx,
                &up,
                &stage.projection.w,
                stage.projection.b.as_ref(),
            )?;
            fused.push(out);
        }

        clock.mark("fusion")?;
        let depth = self.head(ctx, fused.last().expect("at least one stage"), (h, w))?;
        clock.mark("head")?;
        if !keep {
            return Ok(Stages {
                embeddings,
                features: Vec::new(),
                reassembled: Vec::new(),
                fused: Vec::new(),
                depth,
            });
        }
        Ok(Stages {
            embeddings,
            features,
            reassembled,
            fused,
            depth,
        })
    }

    /// Patch position embeddings `[1, N, D]` for a `ph x pw` grid (cached).
    fn positions(&self, ctx: &GpuContext, ph: usize, pw: usize) -> GpuResult<Tensor> {
        if let Some(t) = self.pos_cache.borrow().get(&(ph, pw)) {
            return Ok(t.clone());
        }
        let g = self.grid;
        // transformers keeps the table only when the count matches and H == W.
        let img = if ph * pw == g * g && ph == pw {
            self.pos.clone()
        } else {
            let resize = match self.pos_interpolation {
                PosInterpolation::Size => Resize::bicubic((ph, pw)),
                PosInterpolation::ScaleFactor => Resize {
                    scale_factor: Some((
                        (ph as f64 + 0.1) / g as f64,
                        (pw as f64 + 0.1) / g as f64,
                    )),
                    ..Resize::bicubic((ph, pw))
                },
            };
            resize.forward(ctx, &self.pos)?
        };
        let t = to_tokens(ctx, &img)?;
        self.pos_cache.borrow_mut().insert((ph, pw), t.clone());
        Ok(t)
    }

    /// conv1, bilinear (align_corners) to the input size, conv2, ReLU, conv3,
    /// output activation; after conv1 the work runs in bands of rows so no
    /// tensor exceeds the binding limit (ViT-L at 518x686 needs 180 MB in one piece).
    fn head(&self, ctx: &GpuContext, x: &Tensor, (h, w): (usize, usize)) -> GpuResult<Tensor> {
        let [c1, c2, c3] = &self.head;
        let y = Conv2d::new(1, 1).forward(ctx, x, &c1.w, c1.b.as_ref())?;
        let up = Resize::bilinear((h, w), true);
        let widest = y.dim(1).max(self.config.head_hidden).max(1);
        let budget = (ctx.max_binding_bytes().min(64 << 20) / 4) as usize;
        let band = (budget / (widest * w)).saturating_sub(2).clamp(1, h);
        let relu = Unary::act(Activation::Relu);
        let mut bands = Vec::new();
        for a in (0..h).step_by(band) {
            let b = (a + band).min(h);
            let (ua, ub) = (a.saturating_sub(1), (b + 1).min(h));
            let u = up.forward_rows(ctx, &y, ua, ub - ua)?;
            let conv2 = Conv2d {
                padding: ((a == 0) as usize, (b == h) as usize, 1, 1),
                ..Conv2d::new(1, 0)
            };
            let z = relu.forward(ctx, &conv2.forward(ctx, &u, &c2.w, c2.b.as_ref())?)?;
            let z = Conv2d::new(1, 0).forward(ctx, &z, &c3.w, c3.b.as_ref())?;
            let z = match self.config.kind {
                DepthKind::Relative => relu.forward(ctx, &z)?,
                DepthKind::Metric { max_depth } => {
                    let s = Unary::act(Activation::Sigmoid).forward(ctx, &z)?;
                    Unary::scale(max_depth).forward(ctx, &s)?
                }
            };
            bands.push(z);
        }
        let depth = if bands.len() == 1 {
            bands.pop().expect("one band")
        } else {
            Concat { axis: 2 }.forward(ctx, &bands.iter().collect::<Vec<_>>())?
        };
        depth.reshape(&[1, h, w])
    }
}

/// Per-stage wall times at `debug` log level (each mark waits for the GPU,
/// so it is off otherwise).
struct StageClock<'a> {
    ctx: &'a GpuContext,
    start: Option<std::time::Instant>,
}

impl<'a> StageClock<'a> {
    fn new(ctx: &'a GpuContext) -> Self {
        let start = log::log_enabled!(log::Level::Debug).then(std::time::Instant::now);
        Self { ctx, start }
    }

    fn mark(&mut self, stage: &str) -> GpuResult<()> {
        if let Some(start) = self.start {
            self.ctx.sync()?;
            log::debug!("depth {stage}: {:.3} s", start.elapsed().as_secs_f64());
            self.start = Some(std::time::Instant::now());
        }
        Ok(())
    }
}

fn load_block(
    l: &Loader<'_>,
    naming: Naming,
    c: &DepthConfig,
    i: usize,
) -> Result<Block, WeightError> {
    let (d, m) = (c.hidden, c.mlp_hidden);
    let qkv = naming.qkv(i);
    // One fused [3D, D] projection whatever the file stores: one matmul instead of three.
    let (mut w, mut b) = (Vec::with_capacity(3 * d * d), Vec::with_capacity(3 * d));
    let rows = if qkv.len() == 1 { 3 * d } else { d };
    for p in &qkv {
        w.extend(l.host(&format!("{p}.weight"), &[rows, d])?);
        b.extend(l.host(&format!("{p}.bias"), &[rows])?);
    }
    let ls1 = l.host(&naming.layer_scale(i, 1), &[d])?;
    let ls2 = l.host(&naming.layer_scale(i, 2), &[d])?;
    Ok(Block {
        norm1: l.wb(&naming.block(i, BlockTensor::Norm1), &[d])?,
        qkv: Wb {
            w: l.upload(&w, &[3 * d, d], &qkv[0])?,
            b: Some(l.upload(&b, &[3 * d], &qkv[0])?),
        },
        out: l.scaled_linear(&naming.block(i, BlockTensor::Out), &[d, d], &ls1)?,
        norm2: l.wb(&naming.block(i, BlockTensor::Norm2), &[d])?,
        fc1: l.wb(&naming.block(i, BlockTensor::Fc1), &[m, d])?,
        fc2: l.scaled_linear(&naming.block(i, BlockTensor::Fc2), &[d, m], &ls2)?,
    })
}

/// Every expected tensor present with its shape, and nothing unexpected.
fn check_tensors(weights: &Weights, expected: &[(String, Vec<usize>)]) -> Result<(), DepthError> {
    let extra = weights.check_shapes(expected)?;
    if let Some(first) = extra.first() {
        return Err(DepthError::Config {
            path: weights.path().to_path_buf(),
            msg: format!(
                "{} tensors the configuration does not expect, e.g. '{first}': the config \
                 (encoder size, layer count, neck widths) does not describe this file",
                extra.len()
            ),
        });
    }
    Ok(())
}

/// `[1, C, h, w]` -> `[1, h*w, C]`.
fn to_tokens(ctx: &GpuContext, img: &Tensor) -> GpuResult<Tensor> {
    let s = img.shape();
    let flat = img.reshape(&[s[0], s[1], s[2] * s[3]])?;
    Permute {
        perm: vec![0, 2, 1],
    }
    .forward(ctx, &flat)
}

fn add(ctx: &GpuContext, a: &Tensor, b: &Tensor) -> GpuResult<Tensor> {
    Binary::new(BinaryOp::Add).forward(ctx, a, b)
}

/// DPT's pre-activation residual unit: x + conv2(relu(conv1(relu(x)))).
fn rcu(ctx: &GpuContext, x: &Tensor, convs: &[Wb; 2]) -> GpuResult<Tensor> {
    let relu = Unary::act(Activation::Relu);
    let conv = Conv2d::new(1, 1);
    let y = conv.forward(
        ctx,
        &relu.forward(ctx, x)?,
        &convs[0].w,
        convs[0].b.as_ref(),
    )?;
    let y = conv.forward(
        ctx,
        &relu.forward(ctx, &y)?,
        &convs[1].w,
        convs[1].b.as_ref(),
    )?;
    add(ctx, x, &y)
}
