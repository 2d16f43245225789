//! Transposed 2D convolution (`nn.ConvTranspose2d`): one invocation per
//! output element, or, where the stride equals the kernel (the DPT head's
//! upsampling), a matmul whose patches are shuffled into place.

use super::{add_channel_bias, check_bias, launch_per_output, ConvParams, CONV_TRANSPOSE2D};
use crate::gpu::{GpuContext, GpuError, Result, Tensor};
use crate::ops::elementwise::check_u32;
use crate::ops::HostTensor;

/// Transposed 2D convolution (`nn.ConvTranspose2d`, groups 1, no output padding).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2d {
    /// (vertical, horizontal) stride.
    pub stride: (usize, usize),
    /// Symmetric padding (vertical, horizontal).
    pub padding: (usize, usize),
}

impl ConvTranspose2d {
    /// Kernel = stride, no padding: the DPT reassemble upsampler.
    pub fn new(stride: usize) -> Self {
        Self {
            stride: (stride, stride),
            padding: (0, 0),
        }
    }

    fn params(&self, x: &[usize], w: &[usize], bias: Option<&[usize]>) -> Result<ConvParams> {
        let (&[n, cin, h, wd], &[wcin, cout, kh, kw]) = (x, w) else {
            return Err(GpuError::shape(
                "conv_transpose2d",
                format!("expects x [N,C,H,W] and weight [Cin,Cout,KH,KW], got {x:?} and {w:?}"),
            ));
        };
        if wcin != cin {
            return Err(GpuError::shape(
                "conv_transpose2d",
                format!("input {x:?} vs weight {w:?}"),
            ));
        }
        check_bias("conv_transpose2d", bias, cout)?;
        let (sh, sw) = self.stride;
        let (ph, pw) = self.padding;
        let oh = ((h - 1) * sh + kh).checked_sub(2 * ph);
        let ow = ((wd - 1) * sw + kw).checked_sub(2 * pw);
        let (Some(oh), Some(ow)) = (oh, ow) else {
            return Err(GpuError::shape(
                "conv_transpose2d",
                "padding larger than the output",
            ));
        };
        check_u32("conv_transpose2d", n * cout * oh * ow)?;
        Ok(ConvParams {
            n: n as u32,
            cin: cin as u32,
            h: h as u32,
            w: wd as u32,
            cout: cout as u32,
            oh: oh as u32,
            ow: ow as u32,
            groups: 1,
            kh: kh as u32,
            kw: kw as u32,
            stride_h: sh as u32,
            stride_w: sw as u32,
            pad_top: ph as u32,
            pad_left: pw as u32,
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
        if (p.kh, p.kw) == (p.stride_h, p.stride_w) && self.padding == (0, 0) {
            return patch_expand(ctx, x, w, bias, &p);
        }
        let y = Tensor::uninit(ctx, &p.out_shape())?;
        let taps = p.kh as u64 * p.kw as u64;
        ctx.check_loop_budget(
            "conv_transpose2d",
            taps + p.kh as u64 + taps.div_ceil((p.stride_h * p.stride_w) as u64) * p.cin as u64,
        )?;
        launch_per_output(ctx, &CONV_TRANSPOSE2D, &p, [x, w], bias, &y)?;
        Ok(y)
    }

    /// CPU reference: the scatter form (each input pixel spreads its kernel).
    pub fn reference(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        bias: Option<&HostTensor>,
    ) -> HostTensor {
        let p = self
            .params(&x.shape, &w.shape, bias.map(|b| b.shape.as_slice()))
            .expect("valid conv_transpose2d shapes");
        let (n, cin, h, wd) = (p.n as usize, p.cin as usize, p.h as usize, p.w as usize);
        let (cout, oh, ow, kh, kw) = (
            p.cout as usize,
            p.oh as usize,
            p.ow as usize,
            p.kh as usize,
            p.kw as usize,
        );
        let mut out = vec![0f64; n * cout * oh * ow];
        for b in 0..n {
            for co in 0..cout {
                let bv = bias.map_or(0.0, |t| t.data[co] as f64);
                out[(b * cout + co) * oh * ow..(b * cout + co + 1) * oh * ow].fill(bv);
            }
            for ci in 0..cin {
                for iy in 0..h {
                    for ix in 0..wd {
                        let xv = x.data[((b * cin + ci) * h + iy) * wd + ix] as f64;
                        for co in 0..cout {
                            for ky in 0..kh {
                                for kx in 0..kw {
                                    let oy =
                                        (iy * self.stride.0 + ky) as i64 - self.padding.0 as i64;
                                    let ox =
                                        (ix * self.stride.1 + kx) as i64 - self.padding.1 as i64;
                                    if oy < 0 || ox < 0 || oy >= oh as i64 || ox >= ow as i64 {
                                        continue;
                                    }
                                    let wv = w.data[((ci * cout + co) * kh + ky) * kw + kx] as f64;
                                    out[((b * cout + co) * oh + oy as usize) * ow + ox as usize] +=
                                        xv * wv;
                                }
                            }
                        }
                    }
                }
            }
        }
        HostTensor::new(
            &[n, cout, oh, ow],
            out.into_iter().map(|v| v as f32).collect(),
        )
    }
}

/// y[n, co] += bias[co] for NCHW `y` (a broadcast add; no-op without bias).
/// A transposed convolution whose kernel equals its stride places one
/// kernel-sized patch per input pixel: Wᵀ [Cout·KH·KW, Cin] times the image
/// [Cin, H·W], then the patches are shuffled into place.
fn patch_expand(
    ctx: &GpuContext,
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    p: &ConvParams,
) -> Result<Tensor> {
    let (n, cin, h, wd) = (p.n as usize, p.cin as usize, p.h as usize, p.w as usize);
    let (cout, kh, kw) = (p.cout as usize, p.kh as usize, p.kw as usize);
    let mm = crate::ops::Matmul {
        trans_a: true,
        ..crate::ops::Matmul::default()
    };
    let patches = mm.forward(
        ctx,
        &w.reshape(&[cin, cout * kh * kw])?,
        &x.reshape(&[n, cin, h * wd])?,
        None,
    )?;
    // [n, cout, kh, kw, h, w] -> [n, cout, h, kh, w, kw]
    let shuffled = crate::ops::Permute {
        perm: vec![0, 1, 4, 2, 5, 3],
    }
    .forward(ctx, &patches.reshape(&[n, cout, kh, kw, h, wd])?)?;
    add_channel_bias(ctx, shuffled.reshape(&[n, cout, h * kh, wd * kw])?, bias)
}
