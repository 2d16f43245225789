//! Projection of splats through a camera on the GPU
//! (`shaders/splat/project.wgsl`) and its backward pass. The CPU twin is
//! [`super::reference::project`].
//!
//! The backward pass is the chain rule of the forward written out, in the
//! order the forward computes: opacity (and the antialiasing compensation
//! `sqrt(det Σ / det(Σ + εI))`), the conic as the inverse of the dilated 2D
//! covariance (`dΣ = -Σ⁻¹ G Σ⁻¹`), `Σ₂ = J Σc Jᵀ` (`dΣc = Jᵀ G J`,
//! `dJ = 2 G J Σc`), the clamped projection Jacobian (no gradient to x or y
//! on a clamped side, the clamp value to z), the 2D mean and depth,
//! `Σc = W Σ Wᵀ`, `Σ = M Mᵀ` with `M = R S` (`dM = 2 dΣ M`), the rotation of
//! the normalised quaternion and the normalisation, and the SH colour with
//! its view direction `normalize(mean - centre)`.

use bytemuck::{Pod, Zeroable};

use super::camera::SplatCamera;
use super::gpu::{chunk_len, param_widths, splat_range, Splats};
use super::{RenderOptions, TILE};
use crate::gpu::{kernel::grid_1d, GpuContext, GpuError, Result, Shader, Tensor};

/// `shaders/splat/project.wgsl`.
pub static SHADER: Shader = crate::shader!("splat/project.wgsl");

/// Floats per splat in [`Projection::projected`] (`PROJECTED_STRIDE` in
/// `shaders/splat/common/projected.wgsl`): mean2d.xy, depth, conic.abc,
/// opacity, rgb, radius.xy.
pub const PROJECTED_STRIDE: usize = 12;
/// Floats per splat of the projected gradient: mean2d.xy, conic.abc,
/// opacity, rgb, depth.
pub const V_PROJECTED_STRIDE: usize = 10;

const WG: u32 = 128;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ProjectParams {
    rot: [[f32; 4]; 3],
    trans: [f32; 4],
    centre: [f32; 4],
    focal: [f32; 4],
    n: u32,
    first: u32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    degree: u32,
    coeffs: u32,
    near: f32,
    far: f32,
    eps2d: f32,
    alpha_threshold: f32,
    antialiased: u32,
    _pad: [u32; 3],
}

crate::kernel_entry!(static PROJECT_FORWARD: ProjectParams = SHADER, "project_forward";);
crate::kernel_entry!(static PROJECT_BACKWARD: ProjectParams = SHADER, "project_backward";);

/// The tile grid of an image: (columns, rows) of 16×16 tiles.
pub fn tile_grid(camera: &SplatCamera) -> [u32; 2] {
    [
        camera.size.width.div_ceil(TILE) as u32,
        camera.size.height.div_ceil(TILE) as u32,
    ]
}

/// What the projection writes per splat.
pub struct Projection {
    /// Splats.
    pub len: usize,
    /// `[N, PROJECTED_STRIDE]`.
    pub projected: Tensor,
    /// `[N]` tiles each splat touches (0 when culled), u32.
    pub tile_counts: Tensor,
    /// `[N]` depth sort keys: the bits of the positive depth, `u32::MAX` when culled.
    pub depth_keys: Tensor,
}

fn params(
    splats: &Splats,
    camera: &SplatCamera,
    options: &RenderOptions,
    first: usize,
    n: usize,
) -> ProjectParams {
    let r = camera.rotation;
    let row = |i: usize| {
        [
            r.col(0)[i] as f32,
            r.col(1)[i] as f32,
            r.col(2)[i] as f32,
            0.0,
        ]
    };
    let t = camera.translation;
    let c = camera.centre();
    let tiles = tile_grid(camera);
    let degree = options
        .sh_degree
        .unwrap_or(splats.sh_degree)
        .min(splats.sh_degree);
    ProjectParams {
        rot: [row(0), row(1), row(2)],
        trans: [t.x as f32, t.y as f32, t.z as f32, 0.0],
        centre: [c.x as f32, c.y as f32, c.z as f32, 0.0],
        focal: [
            camera.fx as f32,
            camera.fy as f32,
            camera.cx as f32,
            camera.cy as f32,
        ],
        n: n as u32,
        first: first as u32,
        width: camera.size.width as u32,
        height: camera.size.height as u32,
        tiles_x: tiles[0],
        tiles_y: tiles[1],
        degree: degree as u32,
        coeffs: super::sh_coeffs(splats.sh_degree) as u32,
        near: options.near,
        far: options.far,
        eps2d: options.eps2d,
        alpha_threshold: options.alpha_threshold,
        antialiased: options.antialiased as u32,
        _pad: [0; 3],
    }
}

/// Projects every splat (chunk by chunk).
pub fn project(
    ctx: &GpuContext,
    splats: &Splats,
    camera: &SplatCamera,
    options: &RenderOptions,
) -> Result<Projection> {
    let n = splats.len;
    check_len(n)?;
    let out = Projection {
        len: n,
        projected: Tensor::uninit(ctx, &[n.max(1), PROJECTED_STRIDE])?,
        tile_counts: Tensor::uninit(ctx, &[n.max(1)])?,
        depth_keys: Tensor::uninit(ctx, &[n.max(1)])?,
    };
    let widths = param_widths(splats.sh_degree);
    let chunk = chunk_len(ctx, &widths)?;
    let kernel = PROJECT_FORWARD.kernel().with("WG", WG);
    for first in (0..n).step_by(chunk) {
        let len = chunk.min(n - first);
        let p = params(splats, camera, options, first, len);
        let mut bindings = Vec::with_capacity(8);
        for (t, w) in splats.params().into_iter().zip(widths) {
            bindings.push(splat_range(t, w, first, len)?);
        }
        bindings.push(out.projected.binding());
        bindings.push(out.tile_counts.binding());
        bindings.push(out.depth_keys.binding());
        kernel.launch(ctx, &p, &bindings, grid_1d(ctx, len, WG))?;
    }
    Ok(out)
}

/// Gradients of the splat parameters, one buffer per parameter (the layout
/// of [`Splats`]).
pub struct SplatGrads {
    /// `[N, 3]`.
    pub means: Tensor,
    /// `[N, 3]`.
    pub log_scales: Tensor,
    /// `[N, 4]`.
    pub quats: Tensor,
    /// `[N]`.
    pub opacity_logits: Tensor,
    /// `[N, K, 3]`.
    pub sh: Tensor,
}

impl SplatGrads {
    /// Buffers in [`Splats::params`] order.
    pub fn params(&self) -> [&Tensor; 5] {
        [
            &self.means,
            &self.log_scales,
            &self.quats,
            &self.opacity_logits,
            &self.sh,
        ]
    }
}

/// The parameter gradients from the gradient of the projected splats
/// (`[N, V_PROJECTED_STRIDE]`), for the same camera and options as the
/// forward `projection`.
pub fn project_backward(
    ctx: &GpuContext,
    splats: &Splats,
    camera: &SplatCamera,
    options: &RenderOptions,
    projection: &Projection,
    v_projected: &Tensor,
) -> Result<SplatGrads> {
    let n = splats.len;
    let widths = param_widths(splats.sh_degree);
    let k = super::sh_coeffs(splats.sh_degree);
    let grads = SplatGrads {
        means: Tensor::uninit(ctx, &[n.max(1), 3])?,
        log_scales: Tensor::uninit(ctx, &[n.max(1), 3])?,
        quats: Tensor::uninit(ctx, &[n.max(1), 4])?,
        opacity_logits: Tensor::uninit(ctx, &[n.max(1)])?,
        sh: Tensor::uninit(ctx, &[n.max(1), k, 3])?,
    };
    let chunk = chunk_len(ctx, &widths)?;
    let kernel = PROJECT_BACKWARD.kernel().with("WG", WG);
    for first in (0..n).step_by(chunk) {
        let len = chunk.min(n - first);
        let p = params(splats, camera, options, first, len);
        let mut bindings = Vec::with_capacity(14);
        for (t, w) in splats.params().into_iter().zip(widths) {
            bindings.push(splat_range(t, w, first, len)?);
        }
        bindings.push(projection.projected.binding());
        bindings.push(v_projected.binding());
        for (t, w) in grads.params().into_iter().zip(widths) {
            bindings.push(splat_range(t, w, first, len)?);
        }
        kernel.launch(ctx, &p, &bindings, grid_1d(ctx, len, WG))?;
    }
    Ok(grads)
}

fn check_len(n: usize) -> Result<()> {
    if n >= u32::MAX as usize / PROJECTED_STRIDE {
        return Err(GpuError::shape(
            "splat projection",
            format!("{n} splats exceed u32 indexing"),
        ));
    }
    Ok(())
}
