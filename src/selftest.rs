//! `splatting-tapir selftest`: runs every kernel family on the GPU at fixed
//! sizes and compares it with its CPU reference, so a user can check that a
//! driver computes what the engine expects before trusting a reconstruction.

use std::time::Instant;

use crate::gpu::{GpuContext, Result};
use crate::ops::*;

/// One checked op.
#[derive(Clone, Debug)]
pub struct Check {
    /// What ran.
    pub name: String,
    /// max |gpu - cpu| / max |cpu|.
    pub rel_error: f32,
    /// GPU wall time including readback, in milliseconds.
    pub gpu_ms: f64,
}

impl Check {
    /// Whether the error is within the engine's fp32 tolerance (1e-4).
    pub fn passed(&self) -> bool {
        self.rel_error <= 1e-4
    }
}

/// Deterministic values in [-1, 1) (a 64-bit LCG; no RNG dependency needed).
pub fn pseudo_random(shape: &[usize], seed: u64) -> HostTensor {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let n = shape.iter().product();
    let data = (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect();
    HostTensor::new(shape, data)
}

fn rel_error(got: &HostTensor, want: &HostTensor) -> f32 {
    let scale = want
        .data
        .iter()
        .fold(0f32, |m, v| m.max(v.abs()))
        .max(1e-30);
    let err = got
        .data
        .iter()
        .zip(&want.data)
        .map(|(g, w)| (g - w).abs())
        .fold(
            0f32,
            |m, e| if e.is_nan() { f32::INFINITY } else { m.max(e) },
        );
    err / scale
}

fn check(
    ctx: &GpuContext,
    name: &str,
    want: HostTensor,
    gpu: impl FnOnce() -> Result<crate::Tensor>,
) -> Result<Check> {
    let t = Instant::now();
    let got = HostTensor::from_gpu(ctx, &gpu()?)?;
    Ok(Check {
        name: name.to_string(),
        rel_error: rel_error(&got, &want),
        gpu_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}

/// Runs the checks.
pub fn run(ctx: &GpuContext) -> Result<Vec<Check>> {
    let mut out = Vec::new();
    let up = |t: &HostTensor| t.to_gpu(ctx);

    let (a, b, bias) = (
        pseudo_random(&[197, 384], 1),
        pseudo_random(&[1152, 384], 2),
        pseudo_random(&[1152], 3),
    );
    let (ga, gb, gbias) = (up(&a)?, up(&b)?, up(&bias)?);
    let mm = Matmul {
        act: Activation::GeluErf,
        ..Matmul::linear()
    };
    let want = mm.reference(&a, &b, Some(&bias));
    out.push(check(ctx, "linear 197x384 -> 1152 + GELU", want, || {
        mm.forward(ctx, &ga, &gb, Some(&gbias))
    })?);

    let (x, w, cb) = (
        pseudo_random(&[1, 32, 37, 41], 4),
        pseudo_random(&[48, 32, 3, 3], 5),
        pseudo_random(&[48], 6),
    );
    let (gx, gw, gcb) = (up(&x)?, up(&w)?, up(&cb)?);
    let conv = Conv2d::new(1, 1);
    let want = conv.reference(&x, &w, Some(&cb));
    out.push(check(ctx, "conv2d 3x3 32 -> 48 @ 37x41", want, || {
        conv.forward(ctx, &gx, &gw, Some(&gcb))
    })?);

    let qkv = pseudo_random(&[1, 257, 3 * 384], 7);
    let gqkv = up(&qkv)?;
    let split = |i: usize| {
        let data = qkv
            .data
            .chunks(3 * 384)
            .flat_map(|r| r[i * 384..(i + 1) * 384].to_vec())
            .collect();
        HostTensor::new(&[1, 257, 384], data)
    };
    let attn = Attention::new(6);
    let want = attn.reference(&split(0), &split(1), &split(2));
    out.push(check(
        ctx,
        "attention 257 tokens x 6 heads x 64",
        want,
        || attn.forward_fused(ctx, &gqkv),
    )?);

    let (ln_x, g, beta) = (
        pseudo_random(&[257, 384], 8),
        pseudo_random(&[384], 9),
        pseudo_random(&[384], 10),
    );
    let (gl, gg, gbeta) = (up(&ln_x)?, up(&g)?, up(&beta)?);
    let ln = LayerNorm { eps: 1e-6 };
    let want = ln.reference(&ln_x, &g, Some(&beta));
    out.push(check(ctx, "layer norm 257x384", want, || {
        ln.forward(ctx, &gl, &gg, Some(&gbeta))
    })?);

    let img = pseudo_random(&[1, 3, 37, 37], 11);
    let gimg = up(&img)?;
    let bicubic = Resize::bicubic((50, 61));
    let want = bicubic.reference(&img);
    out.push(check(ctx, "bicubic 37x37 -> 50x61", want, || {
        bicubic.forward(ctx, &gimg)
    })?);

    let grid = pseudo_random(&[1, 1, 500, 2], 12);
    let ggrid = up(&grid)?;
    let gs = GridSample {
        padding: GridPadding::Border,
        align_corners: false,
    };
    let want = gs.reference(&img, &grid);
    out.push(check(ctx, "grid_sample 500 points", want, || {
        gs.forward(ctx, &gimg, &ggrid)
    })?);
    Ok(out)
}
