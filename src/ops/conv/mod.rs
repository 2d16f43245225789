//! Convolutions: conv2d (stride, asymmetric padding, groups), conv-transpose2d
//! and depthwise conv1d over time ('same' or causal padding). NCHW, PyTorch
//! weight layouts.

use bytemuck::{Pod, Zeroable};

mod transpose;
pub use transpose::ConvTranspose2d;

use super::elementwise::check_u32;
use super::{grid_1d, launch, HostTensor};
use crate::gpu::{Entry, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/conv.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/conv.wgsl");

const WG: u32 = 64;
const WG_X: u32 = 16;
const WG_Y: u32 = 4;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
struct ConvParams {
    n: u32,
    cin: u32,
    h: u32,
    w: u32,
    cout: u32,
    oh: u32,
    ow: u32,
    groups: u32,
    kh: u32,
    kw: u32,
    stride_h: u32,
    stride_w: u32,
    pad_top: u32,
    pad_left: u32,
    has_bias: u32,
    co_tiles: u32,
    batch_index: u32,
    p0: u32,
    pcount: u32,
    col_stride: u32,
}

crate::kernel_entry!(static CONV2D: ConvParams = SHADER, "conv2d";);
crate::kernel_entry!(static IM2COL: ConvParams = SHADER, "im2col";);
crate::kernel_entry!(static CONV_TRANSPOSE2D: ConvParams = SHADER, "conv_transpose2d";);
crate::kernel_entry!(static CONV1D_DEPTHWISE: ConvParams = SHADER, "conv1d_depthwise";);

impl ConvParams {
    fn out_shape(&self) -> [usize; 4] {
        [
            self.n as usize,
            self.cout as usize,
            self.oh as usize,
            self.ow as usize,
        ]
    }
}

/// Launches a kernel with one invocation per element of `y` and bindings
/// (x, weight, bias or placeholder, y).
fn launch_per_output(
    ctx: &GpuContext,
    entry: &'static Entry<ConvParams>,
    p: &ConvParams,
    [x, w]: [&Tensor; 2],
    bias: Option<&Tensor>,
    y: &Tensor,
) -> Result<()> {
    let spec = entry.kernel().with("WG", WG);
    let bias = bias.unwrap_or(ctx.placeholder());
    launch(ctx, &spec, p, &[x, w, bias, y], grid_1d(ctx, y.numel(), WG))
}

fn check_bias(op: &'static str, bias: Option<&[usize]>, c: usize) -> Result<()> {
    match bias {
        Some(s) if s != [c] => Err(GpuError::shape(op, format!("bias {s:?}, expected [{c}]"))),
        _ => Ok(()),
    }
}

/// 2D convolution (`nn.Conv2d`, dilation 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2d {
    /// (vertical, horizontal) stride.
    pub stride: (usize, usize),
    /// Padding (top, bottom, left, right); PyTorch's `padding=p` is (p, p, p, p).
    pub padding: (usize, usize, usize, usize),
    /// Channel groups (`groups = Cin` is depthwise).
    pub groups: usize,
}

impl Conv2d {
    /// Stride `s`, symmetric padding `p`, one group.
    pub fn new(stride: usize, padding: usize) -> Self {
        Self {
            stride: (stride, stride),
            padding: (padding, padding, padding, padding),
            groups: 1,
        }
    }

    fn params(&self, x: &[usize], w: &[usize], bias: Option<&[usize]>) -> Result<ConvParams> {
        let (&[n, cin, h, wd], &[cout, cin_g, kh, kw]) = (x, w) else {
            return Err(GpuError::shape(
                "conv2d",
                format!("expects x [N,C,H,W] and weight [Cout,Cin/g,KH,KW], got {x:?} and {w:?}"),
            ));
        };
        let g = self.groups;
        if g == 0 || cin % g != 0 || cout % g != 0 || cin / g != cin_g {
            return Err(GpuError::shape(
                "conv2d",
                format!("input {x:?} and weight {w:?} do not fit {g} groups"),
            ));
        }
        check_bias("conv2d", bias, cout)?;
        let (pt, pb, pl, pr) = self.padding;
        let (sh, sw) = self.stride;
        if h + pt + pb < kh || wd + pl + pr < kw || sh == 0 || sw == 0 {
            return Err(GpuError::shape(
                "conv2d",
                format!("kernel {kh}x{kw} larger than padded input {x:?}"),
            ));
        }
        let oh = (h + pt + pb - kh) / sh + 1;
        let ow = (wd + pl + pr - kw) / sw + 1;
        check_u32("conv2d", n * cout * oh * ow)?;
        check_u32("conv2d", n * cin * h * wd)?;
        Ok(ConvParams {
            n: n as u32,
            cin: cin as u32,
            h: h as u32,
            w: wd as u32,
            cout: cout as u32,
            oh: oh as u32,
            ow: ow as u32,
            groups: g as u32,
            kh: kh as u32,
            kw: kw as u32,
            stride_h: sh as u32,
            stride_w: sw as u32,
            pad_top: pt as u32,
            pad_left: pl as u32,
            has_bias: bias.is_some() as u32,
            co_tiles: (cout / g).div_ceil(4) as u32,
            ..ConvParams::default()
        })
    }

    /// Runs on the GPU: ungrouped convolutions as im2col + matmul (the
    /// engine's fastest kernel), grouped ones with the direct kernel.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
    ) -> Result<Tensor> {
        let p = self.params(x.shape(), w.shape(), bias.map(|b| b.shape()))?;
        if p.groups != 1 {
            return self.forward_direct(ctx, x, w, bias);
        }
        let pointwise =
            (p.kh, p.kw, p.stride_h, p.stride_w) == (1, 1, 1, 1) && self.padding == (0, 0, 0, 0);
        let out_bytes = 4 * (p.n * p.cout * p.oh * p.ow) as u64;
        if pointwise && out_bytes <= ctx.max_binding_bytes() {
            return pointwise_conv(ctx, x, w, bias);
        }
        self.forward_im2col(ctx, x, w, bias, None)
    }

    /// The direct kernel, whatever the groups.
    pub fn forward_direct(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
    ) -> Result<Tensor> {
        let p = self.params(x.shape(), w.shape(), bias.map(|b| b.shape()))?;
        let y = Tensor::uninit(ctx, &p.out_shape())?;
        let window = (p.cin / p.groups) as u64 * (p.kh as u64 * (p.kw as u64 + 1) + 1);
        ctx.check_loop_budget("conv2d (direct)", window)?;
        let spec = CONV2D.kernel().with("WG_X", WG_X).with("WG_Y", WG_Y);
        let groups = [
            p.ow.div_ceil(4).div_ceil(WG_X),
            p.oh.div_ceil(WG_Y),
            p.n * p.groups * p.co_tiles,
        ];
        launch(
            ctx,
            &spec,
            &p,
            &[x, w, bias.unwrap_or(ctx.placeholder()), &y],
            groups,
        )?;
        Ok(y)
    }

    /// The im2col path (groups = 1): per batch item and chunk of output
    /// pixels, a transposed im2col `[pixels, K]`, then the weight `[Cout, K]`
    /// times its transpose with the bias fused per row: `[Cout, pixels]`,
    /// the output's own layout, so a single item in one chunk is the output
    /// and otherwise a contiguous copy places each chunk. By default chunks
    /// keep each temporary under the binding limit and 64 MiB;
    /// `chunk_pixels` sets a smaller chunk.
    pub fn forward_im2col(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
        chunk_pixels: Option<usize>,
    ) -> Result<Tensor> {
        let p = self.params(x.shape(), w.shape(), bias.map(|b| b.shape()))?;
        if p.groups != 1 {
            return Err(GpuError::shape(
                "conv2d",
                "the im2col path needs groups = 1",
            ));
        }
        let kdim = (p.cin * p.kh * p.kw) as usize;
        let (cout, pixels) = (p.cout as usize, (p.oh * p.ow) as usize);
        let budget = ctx.max_binding_bytes().min(64 << 20) as usize / 4;
        // Room for the columns with K padded (below).
        let padded = kdim.next_multiple_of(64);
        let fits = (budget / padded.max(cout)).max(1);
        let chunk = chunk_pixels.unwrap_or(fits).clamp(1, fits).min(pixels);
        ctx.check_loop_budget("im2col", (p.kh * (p.kw + 1)) as u64)?;
        let col_spec = IM2COL.kernel().with("WG", WG);
        let mm = super::Matmul {
            bias_per_row: true,
            ..super::Matmul::linear()
        };
        // K in whole rows of 64 floats (zeros after it, in the weight and the
        // columns) where that is what lets the adapter's fast matmul run:
        // TAPIR's 7x7 stem (K = 147) otherwise takes the scalar fallback,
        // an order of magnitude slower on llvmpipe than the padded product.
        let kp = if padded != kdim
            && 2 * padded <= 3 * kdim
            && mm.kernel_for(ctx, &[cout, kdim], &[chunk, kdim])?
                != mm.kernel_for(ctx, &[cout, padded], &[chunk, padded])?
        {
            padded
        } else {
            kdim
        };
        let w2 = if kp == kdim {
            w.reshape(&[cout, kdim])?
        } else {
            let wp = Tensor::zeros(ctx, &[cout, kp])?;
            super::layout::scatter(ctx, w, &wp, &[cout, kdim], &[kp, 1], 0)?;
            wp
        };
        let columns = |rows: usize| {
            if kp == kdim {
                Tensor::uninit(ctx, &[rows, kp])
            } else {
                Tensor::zeros(ctx, &[rows, kp])
            }
        };
        let p = ConvParams {
            col_stride: kp as u32,
            ..p
        };
        if p.n == 1 && chunk == pixels {
            let col = columns(pixels)?;
            let cp = ConvParams {
                batch_index: 0,
                p0: 0,
                pcount: pixels as u32,
                ..p
            };
            launch(
                ctx,
                &col_spec,
                &cp,
                &[x, &col],
                grid_1d(ctx, pixels * p.cin as usize, WG),
            )?;
            return mm.forward(ctx, &w2, &col, bias)?.reshape(&p.out_shape());
        }
        let y = Tensor::uninit(ctx, &p.out_shape())?;
        for b in 0..p.n {
            for p0 in (0..pixels).step_by(chunk) {
                let pcount = chunk.min(pixels - p0);
                let cp = ConvParams {
                    batch_index: b,
                    p0: p0 as u32,
                    pcount: pcount as u32,
                    ..p
                };
                let col = columns(pcount)?;
                let bound = [x, &col];
                let windows = pcount * p.cin as usize;
                launch(ctx, &col_spec, &cp, &bound, grid_1d(ctx, windows, WG))?;
                let out = mm.forward(ctx, &w2, &col, bias)?;
                // out[co, pc] -> y[b, co, p0 + pc]
                let offset = b as usize * cout * pixels + p0;
                super::layout::scatter(ctx, &out, &y, &[cout, pcount], &[pixels, 1], offset)?;
            }
        }
        Ok(y)
    }

    /// CPU reference (f64 accumulation).
    pub fn reference(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        bias: Option<&HostTensor>,
    ) -> HostTensor {
        let p = self
            .params(&x.shape, &w.shape, bias.map(|b| b.shape.as_slice()))
            .expect("valid conv2d shapes");
        let (cin, h, wd, cout) = (p.cin as usize, p.h as usize, p.w as usize, p.cout as usize);
        let (oh, ow, kh, kw) = (p.oh as usize, p.ow as usize, p.kh as usize, p.kw as usize);
        let (cin_g, cout_g) = (cin / self.groups, cout / self.groups);
        let mut out = vec![0f32; p.n as usize * cout * oh * ow];
        for b in 0..p.n as usize {
            for co in 0..cout {
                let g = co / cout_g;
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut s = bias.map_or(0.0, |t| t.data[co] as f64);
                        for ci in 0..cin_g {
                            for ky in 0..kh {
                                for kx in 0..kw {
                                    let iy =
                                        (oy * self.stride.0 + ky) as i64 - self.padding.0 as i64;
                                    let ix =
                                        (ox * self.stride.1 + kx) as i64 - self.padding.2 as i64;
                                    if iy < 0 || ix < 0 || iy >= h as i64 || ix >= wd as i64 {
                                        continue;
                                    }
                                    let xi = ((b * cin + g * cin_g + ci) * h + iy as usize) * wd
                                        + ix as usize;
                                    let wi = ((co * cin_g + ci) * kh + ky) * kw + kx;
                                    s += x.data[xi] as f64 * w.data[wi] as f64;
                                }
                            }
                        }
                        out[((b * cout + co) * oh + oy) * ow + ox] = s as f32;
                    }
                }
            }
        }
        HostTensor::new(&[p.n as usize, cout, oh, ow], out)
    }
}

fn add_channel_bias(ctx: &GpuContext, y: Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    match bias {
        None => Ok(y),
        Some(b) => {
            let b = b.reshape(&[b.numel(), 1, 1])?;
            super::Binary::new(super::BinaryOp::Add).forward(ctx, &y, &b)
        }
    }
}

/// A 1x1 convolution is W [Cout, Cin] times the image viewed as [Cin, H·W]:
/// one matmul straight into NCHW, no im2col.
fn pointwise_conv(
    ctx: &GpuContext,
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
) -> Result<Tensor> {
    let (&[n, cin, h, wd], cout) = (x.shape(), w.dim(0)) else {
        unreachable!("shapes checked by Conv2d::params")
    };
    let mm = super::Matmul {
        bias_per_row: true,
        ..super::Matmul::default()
    };
    let y = mm.forward(
        ctx,
        &w.reshape(&[cout, cin])?,
        &x.reshape(&[n, cin, h * wd])?,
        bias,
    )?;
    y.reshape(&[n, cout, h, wd])
}

/// Padding of [`Conv1dDepthwise`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Padding1d {
    /// Output as long as the input, `padding="same"` (extra pad on the right for even kernels).
    Same,
    /// All padding on the left: output t sees inputs up to t (online models).
    Causal,
}

/// Depthwise 1D convolution over time: x `[N, C, T]`, weight `[C, 1, K]`, bias `[C]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv1dDepthwise {
    /// Padding rule.
    pub padding: Padding1d,
}

impl Conv1dDepthwise {
    fn params(&self, x: &[usize], w: &[usize], bias: Option<&[usize]>) -> Result<ConvParams> {
        let (&[n, c, t], &[wc, 1, k]) = (x, w) else {
            return Err(GpuError::shape(
                "conv1d_depthwise",
                format!("expects x [N,C,T] and weight [C,1,K], got {x:?} and {w:?}"),
            ));
        };
        if wc != c {
            return Err(GpuError::shape(
                "conv1d_depthwise",
                format!("input {x:?} vs weight {w:?}"),
            ));
        }
        check_bias("conv1d_depthwise", bias, c)?;
        let left = match self.padding {
            Padding1d::Same => (k - 1) / 2,
            Padding1d::Causal => k - 1,
        };
        check_u32("conv1d_depthwise", n * c * t)?;
        Ok(ConvParams {
            n: n as u32,
            cin: c as u32,
            h: 1,
            w: t as u32,
            cout: c as u32,
            oh: 1,
            ow: t as u32,
            groups: c as u32,
            kh: 1,
            kw: k as u32,
            stride_h: 1,
            stride_w: 1,
            pad_top: 0,
            pad_left: left as u32,
            has_bias: bias.is_some() as u32,
            ..ConvParams::default()
        })
    }

    /// Runs on the GPU.
    pub fn forward(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
    ) -> Result<Tensor> {
        let p = self.params(x.shape(), w.shape(), bias.map(|b| b.shape()))?;
        let y = Tensor::uninit(ctx, x.shape())?;
        ctx.check_loop_budget("conv1d_depthwise", p.kw as u64)?;
        launch_per_output(ctx, &CONV1D_DEPTHWISE, &p, [x, w], bias, &y)?;
        Ok(y)
    }

    /// CPU reference.
    pub fn reference(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        bias: Option<&HostTensor>,
    ) -> HostTensor {
        let p = self
            .params(&x.shape, &w.shape, bias.map(|b| b.shape.as_slice()))
            .expect("valid conv1d shapes");
        let (c, t, k, left) = (
            p.cin as usize,
            p.w as usize,
            p.kw as usize,
            p.pad_left as usize,
        );
        let mut out = Vec::with_capacity(x.data.len());
        for b in 0..p.n as usize {
            for ch in 0..c {
                for ti in 0..t {
                    let mut s = bias.map_or(0.0, |v| v.data[ch] as f64);
                    for kk in 0..k {
                        let src = (ti + kk) as i64 - left as i64;
                        if src >= 0 && (src as usize) < t {
                            s += x.data[(b * c + ch) * t + src as usize] as f64
                                * w.data[ch * k + kk] as f64;
                        }
                    }
                    out.push(s as f32);
                }
            }
        }
        HostTensor::new(&x.shape, out)
    }
}
