//! Interpolation with PyTorch's conventions: `F.interpolate` (bilinear,
//! bicubic), `F.grid_sample` (bilinear) and 2x2 average pooling; and JAX's
//! antialiased `jax.image.resize(method="bilinear")`. NCHW.

use bytemuck::{Pod, Zeroable};

use super::elementwise::check_u32;
use super::{grid_1d, launch, HostTensor};
use crate::gpu::{GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/ops/resample.wgsl`.
pub static SHADER: Shader = crate::shader!("ops/resample.wgsl");

const WG: u32 = 256;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ResizeParams {
    planes: u32,
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    align_corners: u32,
    scale_h: f32,
    scale_w: f32,
    row0: u32,
    rows: u32,
    _pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GridParams {
    n: u32,
    c: u32,
    in_h: u32,
    in_w: u32,
    points: u32,
    align_corners: u32,
    padding: u32,
    _pad: u32,
}

crate::kernel_entry!(static BILINEAR: ResizeParams = SHADER, "bilinear";);
crate::kernel_entry!(static BICUBIC: ResizeParams = SHADER, "bicubic";);
crate::kernel_entry!(static ANTIALIASED: ResizeParams = SHADER, "antialiased";);
crate::kernel_entry!(static AVG_POOL2: ResizeParams = SHADER, "avg_pool2";);
crate::kernel_entry!(static GRID_SAMPLE: GridParams = SHADER, "grid_sample";);
crate::kernel_entry!(static SAMPLE_POINTS: PointParams = SHADER, "sample_points";);

fn nchw(op: &'static str, shape: &[usize]) -> Result<(usize, usize, usize)> {
    match shape {
        [n, c, h, w] => Ok((n * c, *h, *w)),
        _ => Err(GpuError::shape(op, format!("expects NCHW, got {shape:?}"))),
    }
}

/// Interpolation kernel of [`Resize`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    /// `mode="bilinear"`.
    Bilinear,
    /// `mode="bicubic"` (A = -0.75, clamped taps).
    Bicubic,
    /// `jax.image.resize(method="bilinear")` (antialias on, JAX's default): a
    /// triangle filter widened by the shrink factor when shrinking, so every
    /// input pixel contributes; identical to [`ResizeMode::Bilinear`] when
    /// enlarging. `align_corners` and `scale_factor` do not apply.
    Antialiased,
}

/// `F.interpolate(x, size=(out_h, out_w), mode, align_corners)`.
///
/// `scale_factor` reproduces calls that pass `scale_factor=` instead of
/// `size=`: PyTorch then maps pixels with 1/scale_factor, not in/out, which
/// gives different values when the output size was rounded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resize {
    /// Kernel.
    pub mode: ResizeMode,
    /// Output height and width.
    pub out: (usize, usize),
    /// Corner pixels aligned (`align_corners=True`).
    pub align_corners: bool,
    /// `(sh, sw)` when the call used `scale_factor=(sh, sw)`.
    pub scale_factor: Option<(f64, f64)>,
}

impl Resize {
    /// Bilinear to a size.
    pub fn bilinear(out: (usize, usize), align_corners: bool) -> Self {
        Self {
            mode: ResizeMode::Bilinear,
            out,
            align_corners,
            scale_factor: None,
        }
    }

    /// JAX's antialiased bilinear to a size.
    pub fn antialiased(out: (usize, usize)) -> Self {
        Self {
            mode: ResizeMode::Antialiased,
            out,
            align_corners: false,
            scale_factor: None,
        }
    }

    /// Bicubic to a size, `align_corners=False`.
    pub fn bicubic(out: (usize, usize)) -> Self {
        Self {
            mode: ResizeMode::Bicubic,
            out,
            align_corners: false,
            scale_factor: None,
        }
    }

    fn params(&self, planes: usize, h: usize, w: usize) -> Result<ResizeParams> {
        let (oh, ow) = self.out;
        check_u32("resize", planes * oh * ow)?;
        if h == 0 || w == 0 || oh == 0 || ow == 0 {
            return Err(GpuError::shape("resize", format!("{h}x{w} to {oh}x{ow}")));
        }
        let (sh, sw) = match self.scale_factor {
            // JAX's resize maps by the sizes only.
            Some((fh, fw)) if self.mode != ResizeMode::Antialiased => (1.0 / fh, 1.0 / fw),
            _ => (h as f64 / oh as f64, w as f64 / ow as f64),
        };
        Ok(ResizeParams {
            planes: planes as u32,
            in_h: h as u32,
            in_w: w as u32,
            out_h: oh as u32,
            out_w: ow as u32,
            align_corners: self.align_corners as u32,
            scale_h: sh as f32,
            scale_w: sw as f32,
            row0: 0,
            rows: oh as u32,
            _pad: [0; 2],
        })
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        self.forward_rows(ctx, x, 0, self.out.0)
    }

    /// Output rows `row0 .. row0 + rows` only, `[N, C, rows, out_w]`: the same
    /// values as those rows of [`Resize::forward`], so a large result can be
    /// produced (and consumed) in bands under the binding limit.
    pub fn forward_rows(
        &self,
        ctx: &GpuContext,
        x: &Tensor,
        row0: usize,
        rows: usize,
    ) -> Result<Tensor> {
        let (planes, h, w) = nchw("resize", x.shape())?;
        if rows == 0 || row0 + rows > self.out.0 {
            return Err(GpuError::shape(
                "resize",
                format!("rows {row0}..{} of {} output rows", row0 + rows, self.out.0),
            ));
        }
        let p = ResizeParams {
            row0: row0 as u32,
            rows: rows as u32,
            ..self.params(planes, h, w)?
        };
        let s = x.shape();
        let y = Tensor::uninit(ctx, &[s[0], s[1], rows, self.out.1])?;
        let entry = match self.mode {
            ResizeMode::Bilinear => &BILINEAR,
            ResizeMode::Bicubic => &BICUBIC,
            ResizeMode::Antialiased => &ANTIALIASED,
        };
        let spec = entry.kernel().with("WG", WG);
        launch(ctx, &spec, &p, &[x, &y], grid_1d(ctx, y.numel(), WG))?;
        Ok(y)
    }

    /// CPU reference, a direct transcription of ATen's upsample kernels (and
    /// of JAX's `compute_weight_mat` for [`ResizeMode::Antialiased`]) in f64.
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let (planes, h, w) = nchw("resize", &x.shape).expect("NCHW");
        let p = self.params(planes, h, w).expect("valid sizes");
        let (oh, ow) = self.out;
        if self.mode == ResizeMode::Antialiased {
            return antialiased_reference(x, (h, w), self.out);
        }
        let cubic = self.mode == ResizeMode::Bicubic;
        let src = |d: usize, out: usize, inp: usize, scale: f32| -> f64 {
            if self.align_corners {
                if out <= 1 {
                    0.0
                } else {
                    d as f64 * (inp - 1) as f64 / (out - 1) as f64
                }
            } else {
                let s = scale as f64 * (d as f64 + 0.5) - 0.5;
                if cubic {
                    s
                } else {
                    s.max(0.0)
                }
            }
        };
        let mut out = Vec::with_capacity(planes * oh * ow);
        for pl in 0..planes {
            let img = &x.data[pl * h * w..(pl + 1) * h * w];
            let at = |yy: i64, xx: i64| -> f64 {
                img[yy.clamp(0, h as i64 - 1) as usize * w + xx.clamp(0, w as i64 - 1) as usize]
                    as f64
            };
            for oy in 0..oh {
                let sy = src(oy, oh, h, p.scale_h);
                for ox in 0..ow {
                    let sx = src(ox, ow, w, p.scale_w);
                    let v = if cubic {
                        let (fy, fx) = (sy.floor(), sx.floor());
                        let (wy, wx) = (cubic_weights(sy - fy), cubic_weights(sx - fx));
                        let (y0, x0) = (fy as i64 - 1, fx as i64 - 1);
                        let mut acc = 0.0;
                        for (r, wr) in (0i64..).zip(wy) {
                            let row: f64 = (0i64..)
                                .zip(wx)
                                .map(|(c, wc)| wc * at(y0 + r, x0 + c))
                                .sum();
                            acc += wr * row;
                        }
                        acc
                    } else {
                        let (y0, x0) = ((sy as usize).min(h - 1), (sx as usize).min(w - 1));
                        let (ly, lx) = (sy - y0 as f64, sx - x0 as f64);
                        let (y0, x0) = (y0 as i64, x0 as i64);
                        let (y1, x1) = ((y0 + 1).min(h as i64 - 1), (x0 + 1).min(w as i64 - 1));
                        (1.0 - ly) * ((1.0 - lx) * at(y0, x0) + lx * at(y0, x1))
                            + ly * ((1.0 - lx) * at(y1, x0) + lx * at(y1, x1))
                    };
                    out.push(v as f32);
                }
            }
        }
        HostTensor::new(&[x.shape[0], x.shape[1], oh, ow], out)
    }
}

/// JAX's weight matrix of one axis, `[out][in]`: the triangle kernel at
/// `|sample - i| / max(in/out, 1)`, each row normalised to sum 1.
fn triangle_weights(inp: usize, out: usize) -> Vec<Vec<f64>> {
    let inv_scale = inp as f64 / out as f64;
    let width = inv_scale.max(1.0);
    (0..out)
        .map(|o| {
            let sample = (o as f64 + 0.5) * inv_scale - 0.5;
            let w: Vec<f64> = (0..inp)
                .map(|i| (1.0 - (sample - i as f64).abs() / width).max(0.0))
                .collect();
            let sum: f64 = w.iter().sum();
            w.iter().map(|v| v / sum).collect()
        })
        .collect()
}

fn antialiased_reference(
    x: &HostTensor,
    (h, w): (usize, usize),
    (oh, ow): (usize, usize),
) -> HostTensor {
    let (wy, wx) = (triangle_weights(h, oh), triangle_weights(w, ow));
    let mut out = Vec::with_capacity(x.data.len() / (h * w) * oh * ow);
    for img in x.data.chunks(h * w) {
        for ry in &wy {
            for rx in &wx {
                let mut acc = 0.0;
                for (yy, &a) in ry.iter().enumerate() {
                    if a != 0.0 {
                        let row = &img[yy * w..(yy + 1) * w];
                        acc += a * rx.iter().zip(row).map(|(b, &v)| b * v as f64).sum::<f64>();
                    }
                }
                out.push(acc as f32);
            }
        }
    }
    HostTensor::new(&[x.shape[0], x.shape[1], oh, ow], out)
}

fn cubic_weights(t: f64) -> [f64; 4] {
    let a = -0.75;
    let near = |x: f64| ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// Padding mode of [`GridSample`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GridPadding {
    /// Taps outside the image are 0.
    Zeros,
    /// Coordinates are clamped to the image.
    Border,
}

/// `F.grid_sample(x, grid, mode="bilinear", padding_mode, align_corners)`.
///
/// `x` is `[N, C, H, W]`, `grid` is `[N, Hg, Wg, 2]` of (x, y) in [-1, 1];
/// the output is `[N, C, Hg, Wg]`. Point sampling is the case Hg = 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridSample {
    /// Out-of-image handling.
    pub padding: GridPadding,
    /// Corner pixel centres at ±1 (`align_corners=True`).
    pub align_corners: bool,
}

impl GridSample {
    fn params(&self, x: &[usize], grid: &[usize]) -> Result<(GridParams, Vec<usize>)> {
        let (&[n, c, h, w], &[gn, gh, gw, 2]) = (x, grid) else {
            return Err(GpuError::shape(
                "grid_sample",
                format!("expects x [N,C,H,W] and grid [N,Hg,Wg,2], got {x:?} and {grid:?}"),
            ));
        };
        if gn != n {
            return Err(GpuError::shape(
                "grid_sample",
                format!("batch {n} vs grid batch {gn}"),
            ));
        }
        check_u32("grid_sample", n * c * gh * gw)?;
        let p = GridParams {
            n: n as u32,
            c: c as u32,
            in_h: h as u32,
            in_w: w as u32,
            points: (gh * gw) as u32,
            align_corners: self.align_corners as u32,
            padding: (self.padding == GridPadding::Border) as u32,
            _pad: 0,
        };
        Ok((p, vec![n, c, gh, gw]))
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor, grid: &Tensor) -> Result<Tensor> {
        let (p, out) = self.params(x.shape(), grid.shape())?;
        let y = Tensor::uninit(ctx, &out)?;
        let spec = GRID_SAMPLE.kernel().with("WG", WG);
        launch(ctx, &spec, &p, &[x, grid, &y], grid_1d(ctx, y.numel(), WG))?;
        Ok(y)
    }

    /// CPU reference (ATen's grid_sampler_2d, bilinear, in f64).
    pub fn reference(&self, x: &HostTensor, grid: &HostTensor) -> HostTensor {
        let (p, out) = self.params(&x.shape, &grid.shape).expect("valid shapes");
        let (c, h, w, pts) = (
            p.c as usize,
            p.in_h as usize,
            p.in_w as usize,
            p.points as usize,
        );
        let unnorm = |g: f64, size: usize| -> f64 {
            let v = if self.align_corners {
                (g + 1.0) / 2.0 * (size - 1) as f64
            } else {
                ((g + 1.0) * size as f64 - 1.0) / 2.0
            };
            match self.padding {
                GridPadding::Border => v.clamp(0.0, (size - 1) as f64),
                GridPadding::Zeros => v,
            }
        };
        let mut data = Vec::with_capacity(out.iter().product());
        for b in 0..p.n as usize {
            for ch in 0..c {
                let img = &x.data[(b * c + ch) * h * w..(b * c + ch + 1) * h * w];
                let tap = |yy: i64, xx: i64| -> f64 {
                    if yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                        0.0
                    } else {
                        img[yy as usize * w + xx as usize] as f64
                    }
                };
                for pt in 0..pts {
                    let g = (b * pts + pt) * 2;
                    let gx = unnorm(grid.data[g] as f64, w);
                    let gy = unnorm(grid.data[g + 1] as f64, h);
                    let (x0, y0) = (gx.floor(), gy.floor());
                    let (lx, ly) = (gx - x0, gy - y0);
                    let (xi, yi) = (x0 as i64, y0 as i64);
                    let v = (1.0 - ly) * ((1.0 - lx) * tap(yi, xi) + lx * tap(yi, xi + 1))
                        + ly * ((1.0 - lx) * tap(yi + 1, xi) + lx * tap(yi + 1, xi + 1));
                    data.push(v as f32);
                }
            }
        }
        HostTensor::new(&out, data)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PointParams {
    batch: u32,
    frames: u32,
    h: u32,
    w: u32,
    c4: u32,
    points: u32,
    padding: u32,
    _pad: u32,
}

/// Trilinear point samples of a channels-last volume `[B, T, H, W, C]` at
/// points `[B, N, 3]` of (t, y, x) in cell-centre coordinates (cell i spans
/// i - 0.5 .. i + 0.5), giving `[B, N, C]`: a 5-D `F.grid_sample`
/// (align_corners=False) with the unnormalisation done by the caller, as
/// trackers sample feature grids at query points. C must be a multiple of 4.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SamplePoints {
    /// Out-of-volume handling.
    pub padding: GridPadding,
}

impl SamplePoints {
    fn params(&self, volume: &[usize], points: &[usize]) -> Result<PointParams> {
        let (&[b, t, h, w, c], &[pb, n, 3]) = (volume, points) else {
            return Err(GpuError::shape(
                "sample_points",
                format!(
                    "expects volume [B,T,H,W,C] and points [B,N,3], got {volume:?} and {points:?}"
                ),
            ));
        };
        if pb != b || c % 4 != 0 || t * h * w == 0 {
            return Err(GpuError::shape(
                "sample_points",
                format!("volume {volume:?} and points {points:?}: same batch, C a multiple of 4"),
            ));
        }
        check_u32("sample_points", b * n * c)?;
        check_u32("sample_points", b * t * h * w * c)?;
        Ok(PointParams {
            batch: b as u32,
            frames: t as u32,
            h: h as u32,
            w: w as u32,
            c4: (c / 4) as u32,
            points: n as u32,
            padding: (self.padding == GridPadding::Border) as u32,
            _pad: 0,
        })
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, volume: &Tensor, points: &Tensor) -> Result<Tensor> {
        let p = self.params(volume.shape(), points.shape())?;
        let c = volume.dim(-1);
        let y = Tensor::uninit(ctx, &[p.batch as usize, p.points as usize, c])?;
        let spec = SAMPLE_POINTS.kernel().with("WG", WG);
        let n = (p.batch * p.points * p.c4) as usize;
        launch(ctx, &spec, &p, &[volume, points, &y], grid_1d(ctx, n, WG))?;
        Ok(y)
    }

    /// CPU reference (f64).
    pub fn reference(&self, volume: &HostTensor, points: &HostTensor) -> HostTensor {
        let p = self
            .params(&volume.shape, &points.shape)
            .expect("valid shapes");
        let (t, h, w) = (p.frames as usize, p.h as usize, p.w as usize);
        let c = p.c4 as usize * 4;
        let mut out = Vec::with_capacity(p.batch as usize * p.points as usize * c);
        for b in 0..p.batch as usize {
            for n in 0..p.points as usize {
                let q = &points.data[(b * p.points as usize + n) * 3..][..3];
                let coord = |v: f32, size: usize| -> f64 {
                    match self.padding {
                        GridPadding::Border => (v as f64).clamp(0.0, (size - 1) as f64),
                        GridPadding::Zeros => v as f64,
                    }
                };
                let (ct, cy, cx) = (coord(q[0], t), coord(q[1], h), coord(q[2], w));
                let (ft, fy, fx) = (ct.floor(), cy.floor(), cx.floor());
                for ch in 0..c {
                    let mut acc = 0.0;
                    for (dt, dy, dx) in (0..8).map(|k| (k >> 2, (k >> 1) & 1, k & 1)) {
                        let (tt, yy, xx) = (ft as i64 + dt, fy as i64 + dy, fx as i64 + dx);
                        let wgt = (1.0 - (ct - tt as f64).abs())
                            * (1.0 - (cy - yy as f64).abs())
                            * (1.0 - (cx - xx as f64).abs());
                        let inside = (0..t as i64).contains(&tt)
                            && (0..h as i64).contains(&yy)
                            && (0..w as i64).contains(&xx);
                        if inside && wgt != 0.0 {
                            let cell = ((b * t + tt as usize) * h + yy as usize) * w + xx as usize;
                            acc += wgt * volume.data[cell * c + ch] as f64;
                        }
                    }
                    out.push(acc as f32);
                }
            }
        }
        HostTensor::new(&[p.batch as usize, p.points as usize, c], out)
    }
}

/// `F.avg_pool2d(x, 2, 2)` (floor mode).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AvgPool2;

impl AvgPool2 {
    fn params(shape: &[usize]) -> Result<ResizeParams> {
        let (planes, h, w) = nchw("avg_pool2", shape)?;
        Ok(ResizeParams {
            planes: planes as u32,
            in_h: h as u32,
            in_w: w as u32,
            out_h: (h / 2) as u32,
            out_w: (w / 2) as u32,
            align_corners: 0,
            scale_h: 2.0,
            scale_w: 2.0,
            row0: 0,
            rows: (h / 2) as u32,
            _pad: [0; 2],
        })
    }

    /// Runs on the GPU.
    pub fn forward(&self, ctx: &GpuContext, x: &Tensor) -> Result<Tensor> {
        let p = Self::params(x.shape())?;
        let s = x.shape();
        let y = Tensor::uninit(ctx, &[s[0], s[1], s[2] / 2, s[3] / 2])?;
        let spec = AVG_POOL2.kernel().with("WG", WG);
        launch(ctx, &spec, &p, &[x, &y], grid_1d(ctx, y.numel(), WG))?;
        Ok(y)
    }

    /// CPU reference.
    pub fn reference(&self, x: &HostTensor) -> HostTensor {
        let p = Self::params(&x.shape).expect("NCHW");
        let (h, w, oh, ow) = (
            p.in_h as usize,
            p.in_w as usize,
            p.out_h as usize,
            p.out_w as usize,
        );
        let mut data = Vec::with_capacity(p.planes as usize * oh * ow);
        for pl in 0..p.planes as usize {
            let img = &x.data[pl * h * w..];
            for oy in 0..oh {
                for ox in 0..ow {
                    let at = |dy: usize, dx: usize| img[(2 * oy + dy) * w + 2 * ox + dx];
                    data.push(0.25 * (at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)));
                }
            }
        }
        HostTensor::new(&[x.shape[0], x.shape[1], oh, ow], data)
    }
}
