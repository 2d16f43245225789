//! Weight-free point tracking: pyramidal Lucas-Kanade on the GPU
//! (`shaders/track/klt.wgsl`), as OpenCV's `calcOpticalFlowPyrLK`
//! computes it (Bouguet's pyramidal iteration, 21×21 window, 4 levels, 30
//! iterations or ε = 0.01, min-eigenvalue threshold 1e-4), with a
//! forward-backward check, and Shi-Tomasi corners as `goodFeaturesToTrack`
//! chooses them. Queries and outputs are the TAPIR tracker's ([`Query`],
//! [`Tracks`]), so the same `(t, y, x)` files work with either; a query on
//! any frame is tracked forwards and backwards from its frame, and a point
//! once lost stays lost.
//!
//! The window samples are rounded as OpenCV's fixed-point code rounds them
//! (14-bit bilinear weights, 5 fractional bits of intensity); OpenCV sums
//! them in f32 in SIMD order, this in another, so positions agree to about
//! 1e-3 px rather than bit for bit.

pub mod anchor;
mod corners;
mod pyramid;

use pyramid::padded_size;
pub use pyramid::{grey, Level, Pyramid};

pub use corners::{
    corner_queries, corners, corners_away_from, min_eigen_map, redetect, select_corners,
    CornerOptions,
};

use bytemuck::{Pod, Zeroable};

use super::clip::Query;
use super::clip::{Clip, PointTracker, Tracks};
use super::config::TrackError;
use crate::geometry::ImageSize;
use crate::gpu::kernel::grid_1d;
use crate::gpu::{AdapterClass, GpuContext, Result as GpuResult, Shader, Tensor};

/// `shaders/track/klt.wgsl`.
pub static SHADER: Shader = crate::shader!("track/klt.wgsl");

/// `shaders/track/klt_lanes.wgsl`: the solve on CPU adapters.
pub static LANES_SHADER: Shader = crate::shader!("track/klt_lanes.wgsl");

const WG: u32 = 64;
/// Lanes of a point's workgroup in `lk_lanes`: llvmpipe's SIMD width and
/// subgroup size on AVX2.
const LANES_WG: u32 = 8;
/// Largest window side: the fixed-point sums stay within i32 and the
/// per-invocation loop within llvmpipe's budget.
pub const MAX_WINDOW: usize = 31;
/// Padding, in pixels on every side, of the levels the CPU solve
/// (`lk_lanes`) reads: the largest window to the left and above; to the
/// right and below, what it reads past a window at the last pixel (texels
/// up to 47 bytes on, and the last lanes' bands up to 32 rows on).
const PAD: usize = 48;
/// Logit written for visible (negative) and lost (positive) points, so
/// [`Tracks::visible`]'s rule reads KLT's status.
const LOGIT: f32 = 20.0;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
struct KltParams {
    width: u32,
    height: u32,
    src_width: u32,
    src_height: u32,
    n: u32,
    level: u32,
    win: u32,
    iterations: u32,
    eps2: f32,
    min_eig: f32,
    last_level: u32,
    /// Texels per row of a padded level (`pad_bytes`, `pad_grads`).
    stride: u32,
}

crate::kernel_entry!(static GREY: KltParams = SHADER, "grey";);
crate::kernel_entry!(static PYR_DOWN: KltParams = SHADER, "pyr_down";);
crate::kernel_entry!(static SCHARR: KltParams = SHADER, "scharr";);
crate::kernel_entry!(static LK_LEVEL: KltParams = SHADER, "lk_level";);
crate::kernel_entry!(static PAD_BYTES: KltParams = LANES_SHADER, "pad_bytes";);
crate::kernel_entry!(static PAD_GRADS: KltParams = LANES_SHADER, "pad_grads";);
crate::kernel_entry!(static LK_LANES: () = LANES_SHADER, "lk_lanes";);
crate::kernel_entry!(static MIN_EIGEN: KltParams = SHADER, "min_eigen";);

/// OpenCV's defaults, and the forward-backward check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KltOptions {
    /// Window side in pixels (odd, at most [`MAX_WINDOW`]).
    pub window: usize,
    /// Pyramid levels including the full image (OpenCV's maxLevel + 1);
    /// fewer where the image is too small for the window.
    pub levels: usize,
    /// Iterations per level.
    pub iterations: u32,
    /// Stop when the update moves less than this, pixels.
    pub epsilon: f32,
    /// Lost below this minimum eigenvalue of the window's gradient matrix.
    pub min_eigen: f32,
    /// Lost when tracking back lands farther than this from the start,
    /// pixels; `None` skips the check.
    pub forward_backward: Option<f32>,
    /// Which kernel runs the solve (a kernel choice: both compute the same).
    pub kernel: KltKernel,
    /// Re-align every observation against its query frame after tracking
    /// ([`anchor`]: an affine warp with gain and bias, on the CPU), so the
    /// frame-to-frame errors do not add up along a track. `None` is
    /// OpenCV's tracker as it is.
    pub anchor: Option<anchor::AnchorOptions>,
}

/// The kernel that runs the iterative solve. Both compute the same thing
/// with the same rounding; they differ in how they use the device
/// (`shaders/track/klt_lanes.wgsl` says why there are two).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KltKernel {
    /// `Lanes` on CPU adapters where a level's padded textures fit the
    /// device's limits, else `Workgroups`.
    #[default]
    Auto,
    /// One subgroup of 8 lanes per point, reading levels from padded
    /// textures (falls back to `Workgroups` where they do not fit the
    /// device's limits or it has no subgroups of 8).
    Lanes,
    /// One workgroup per point, its lanes sharing the window in workgroup
    /// memory.
    Workgroups,
}

impl Default for KltOptions {
    fn default() -> Self {
        Self {
            window: 21,
            levels: 4,
            iterations: 30,
            epsilon: 0.01,
            min_eigen: 1e-4,
            forward_backward: Some(1.0),
            kernel: KltKernel::Auto,
            anchor: None,
        }
    }
}

/// Whether `kernel` runs as `lk_lanes` for a level of `size` (else as
/// `lk_level`).
fn runs_lanes(ctx: &GpuContext, kernel: KltKernel, size: ImageSize) -> bool {
    let (texels, rows) = padded_size(size);
    let max_side = ctx.limits().max_texture_dimension_2d as usize;
    let fits = texels <= max_side
        && rows <= max_side
        && (texels * rows * 16) as u64 <= ctx.max_binding_bytes();
    let lanes = match kernel {
        KltKernel::Auto => ctx.kernel_class() == AdapterClass::Cpu,
        KltKernel::Lanes => true,
        KltKernel::Workgroups => false,
    };
    // A point's lanes must be one subgroup (they sum by subgroupAdd).
    let subgroups = ctx.features().subgroups && ctx.adapter_info().subgroup_min_size >= LANES_WG;
    lanes && fits && subgroups
}

/// The tracker.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Klt {
    /// Options.
    pub options: KltOptions,
}

fn dispatch(
    ctx: &GpuContext,
    entry: &'static crate::gpu::Entry<KltParams>,
    p: &KltParams,
    bufs: &[&Tensor],
    threads: usize,
) -> GpuResult<()> {
    dispatch_lanes(ctx, entry, p, bufs, threads, WG)
}

/// Lanes of a point's workgroup, each taking whole window rows (a kernel
/// choice, so `SPLATTING_TAPIR_KERNELS` overrides it): one 8-wide SIMD
/// batch on a CPU adapter (llvmpipe runs a larger workgroup
/// as several batches that must meet at every barrier), a 32-lane warp
/// elsewhere (21 rows of the default window keep most of it busy).
fn lk_lanes(ctx: &GpuContext) -> u32 {
    if ctx.kernel_class() == AdapterClass::Cpu {
        8
    } else {
        32
    }
}

fn dispatch_lanes(
    ctx: &GpuContext,
    entry: &'static crate::gpu::Entry<KltParams>,
    p: &KltParams,
    bufs: &[&Tensor],
    threads: usize,
    wg: u32,
) -> GpuResult<()> {
    let kernel = entry.kernel().with("WG", wg);
    let bindings: Vec<_> = bufs.iter().map(|t| t.binding()).collect();
    kernel.launch(ctx, p, &bindings, grid_1d(ctx, threads, wg))
}

impl Klt {
    /// Levels OpenCV builds for an image of `size`: it stops halving when
    /// the next level would be no larger than the window.
    pub fn level_count(&self, size: ImageSize) -> usize {
        let (mut w, mut h) = (size.width, size.height);
        let mut n = 1;
        while n < self.options.levels {
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            if nw <= self.options.window || nh <= self.options.window {
                break;
            }
            (w, h) = (nw, nh);
            n += 1;
        }
        n
    }

    /// The kernel that runs the solve on levels of `size`: `Lanes` or
    /// `Workgroups` (what `Auto` and the fallbacks resolve to).
    pub fn kernel_for(&self, ctx: &GpuContext, size: ImageSize) -> KltKernel {
        if runs_lanes(ctx, self.options.kernel, size) {
            KltKernel::Lanes
        } else {
            KltKernel::Workgroups
        }
    }

    /// `calcOpticalFlowPyrLK` from `prev` to `next` for `points` (OpenCV
    /// pixel convention: (0, 0) is the top-left pixel's centre) of which
    /// `live` are tracked; returns the new positions and which are still
    /// tracked.
    pub fn flow(
        &self,
        ctx: &GpuContext,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[[f32; 2]],
        live: &[bool],
    ) -> GpuResult<(Vec<[f32; 2]>, Vec<bool>)> {
        let n = points.len();
        if n == 0 {
            return Ok((Vec::new(), Vec::new()));
        }
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let prev_pts = Tensor::from_slice(ctx, &flat, &[n, 2])?;
        let next_pts = Tensor::from_slice(ctx, &flat, &[n, 2])?;
        let status: Vec<u32> = live.iter().map(|&l| l as u32).collect();
        let status = Tensor::from_u32(ctx, &status, &[n])?;
        let levels = prev.levels.len().min(next.levels.len());
        for l in (0..levels).rev() {
            let (a, b) = (&prev.levels[l], &next.levels[l]);
            let p = KltParams {
                width: a.size.width as u32,
                height: a.size.height as u32,
                n: n as u32,
                level: l as u32,
                win: self.options.window as u32,
                iterations: self.options.iterations,
                eps2: self.options.epsilon * self.options.epsilon,
                min_eig: self.options.min_eigen,
                last_level: (l == 0) as u32,
                ..Default::default()
            };
            match (&a.padded, &b.padded) {
                (Some(pa), Some(pb)) => {
                    let win = self.options.window;
                    let kernel = LK_LANES
                        .kernel()
                        .with("WG", LANES_WG)
                        .with("WIN", win as u32)
                        .with("CHUNKS", win.div_ceil(4) as u32)
                        .with("ROWS", win.div_ceil(LANES_WG as usize) as u32)
                        .with("PAD", PAD as u32);
                    // The shader's `LanesLevel`, in storage (the shader says why).
                    let level = Tensor::from_u32(
                        ctx,
                        &[
                            p.width,
                            p.height,
                            p.level,
                            p.last_level,
                            p.n,
                            p.iterations,
                            p.eps2.to_bits(),
                            p.min_eig.to_bits(),
                        ],
                        &[8],
                    )?;
                    let bufs = [
                        prev_pts.binding(),
                        next_pts.binding(),
                        status.binding(),
                        level.binding(),
                    ];
                    kernel.launch_with_textures(
                        ctx,
                        &(),
                        &bufs,
                        &[&pa.bytes, &pa.grads, &pb.bytes],
                        grid_1d(ctx, n * LANES_WG as usize, LANES_WG),
                    )?;
                }
                _ => {
                    // One workgroup per point (the lanes share its window).
                    let lanes = lk_lanes(ctx);
                    dispatch_lanes(
                        ctx,
                        &LK_LEVEL,
                        &p,
                        &[
                            &a.image, &a.dx, &a.dy, &b.image, &prev_pts, &next_pts, &status,
                        ],
                        n * lanes as usize,
                        lanes,
                    )?;
                }
            }
        }
        let pos = next_pts.to_vec(ctx)?;
        let st = status.to_u32_vec(ctx)?;
        let out: Vec<[f32; 2]> = pos.chunks(2).map(|c| [c[0], c[1]]).collect();
        // A point that left the image or went non-finite is lost.
        let ok: Vec<bool> = (0..n)
            .map(|i| st[i] != 0 && out[i].iter().all(|v| v.is_finite()))
            .collect();
        Ok((out, ok))
    }

    /// `flow` with the forward-backward check: a point is kept where
    /// tracking its result back lands within the threshold of where it started.
    fn checked_flow(
        &self,
        ctx: &GpuContext,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[[f32; 2]],
        live: &[bool],
    ) -> GpuResult<(Vec<[f32; 2]>, Vec<bool>)> {
        let (fwd, mut ok) = self.flow(ctx, prev, next, points, live)?;
        if let Some(limit) = self.options.forward_backward {
            let (back, back_ok) = self.flow(ctx, next, prev, &fwd, &ok)?;
            for i in 0..points.len() {
                let d = ((back[i][0] - points[i][0]).powi(2) + (back[i][1] - points[i][1]).powi(2))
                    .sqrt();
                ok[i] = ok[i] && back_ok[i] && d <= limit;
            }
        }
        Ok((fwd, ok))
    }
}

impl PointTracker for Klt {
    /// [`Klt::track`], calling `progress(done, total)` after each frame pair.
    fn track_with_progress(
        &self,
        ctx: &GpuContext,
        clip: &Clip,
        queries: &[Query],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Tracks, TrackError> {
        let o = &self.options;
        if o.window % 2 == 0 || o.window < 3 || o.window > MAX_WINDOW {
            return Err(TrackError::Input(format!(
                "KLT window {} must be odd, 3..={MAX_WINDOW}",
                o.window
            )));
        }
        let t = clip.len();
        let size = clip.size();
        if let Some((i, q)) = queries.iter().enumerate().find(|(_, q)| {
            q.frame >= t || !(q.x.is_finite() && q.y.is_finite()) || !size.contains(q.x, q.y)
        }) {
            return Err(TrackError::Input(format!(
                "query {i} {q:?} is not on a frame 0..{t} inside the {size} image"
            )));
        }
        let n = queries.len();
        // OpenCV's convention inside: pixel centres at integers.
        let mut pos = vec![[0f32; 2]; n * t];
        let mut vis = vec![false; n * t];
        for (i, q) in queries.iter().enumerate() {
            pos[i * t + q.frame] = [q.x - 0.5, q.y - 0.5];
            vis[i * t + q.frame] = true;
        }
        let backward_needed = queries.iter().any(|q| q.frame > 0);
        let total = (t - 1) * (1 + backward_needed as usize);
        let mut done = 0;
        // Forward: frame f to f + 1 for the points that started at or before f.
        let mut pyr_prev = self.pyramid(ctx, &clip.frames()[0])?;
        for f in 0..t.saturating_sub(1) {
            let pyr_next = self.pyramid(ctx, &clip.frames()[f + 1])?;
            let pts: Vec<[f32; 2]> = (0..n).map(|i| pos[i * t + f]).collect();
            let live: Vec<bool> = (0..n)
                .map(|i| queries[i].frame <= f && vis[i * t + f])
                .collect();
            let (next, ok) = self.checked_flow(ctx, &pyr_prev, &pyr_next, &pts, &live)?;
            for i in 0..n {
                if queries[i].frame <= f {
                    // Lost points keep their last position, invisible.
                    pos[i * t + f + 1] = if ok[i] { next[i] } else { pts[i] };
                    vis[i * t + f + 1] = ok[i];
                }
            }
            pyr_prev = pyr_next;
            done += 1;
            progress(done, total);
        }
        if backward_needed {
            let mut pyr_prev = self.pyramid(ctx, &clip.frames()[t - 1])?;
            for f in (1..t).rev() {
                let pyr_next = self.pyramid(ctx, &clip.frames()[f - 1])?;
                let pts: Vec<[f32; 2]> = (0..n).map(|i| pos[i * t + f]).collect();
                let live: Vec<bool> = (0..n)
                    .map(|i| queries[i].frame >= f && vis[i * t + f])
                    .collect();
                let (next, ok) = self.checked_flow(ctx, &pyr_prev, &pyr_next, &pts, &live)?;
                for i in 0..n {
                    if queries[i].frame >= f {
                        pos[i * t + f - 1] = if ok[i] { next[i] } else { pts[i] };
                        vis[i * t + f - 1] = ok[i];
                    }
                }
                pyr_prev = pyr_next;
                done += 1;
                progress(done, total);
            }
        }
        if let Some(a) = &o.anchor {
            let grey: Vec<anchor::Grey> = clip.frames().iter().map(anchor::Grey::of).collect();
            let query_frames: Vec<usize> = queries.iter().map(|q| q.frame).collect();
            let r = anchor::refine_to_anchors(&grey, &query_frames, &mut pos, &mut vis, a);
            log::debug!(
                "KLT anchored: {} observations aligned, {} lost, median shift {:.3} px",
                r.aligned,
                r.lost,
                r.median_shift_px
            );
        }
        let logit: Vec<f32> = vis
            .iter()
            .map(|&v| if v { -LOGIT } else { LOGIT })
            .collect();
        Ok(Tracks {
            points: n,
            frames: t,
            tracks: pos.iter().flat_map(|p| [p[0] + 0.5, p[1] + 0.5]).collect(),
            occlusion: logit.clone(),
            expected_dist: logit,
        })
    }
}
