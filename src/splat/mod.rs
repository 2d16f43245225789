//! 3D Gaussian Splatting: splats, the camera they are seen through, and the
//! renderer, on the CPU in f64 (`reference`) as the oracle of the GPU
//! kernels.

pub mod adam;
pub mod camera;
pub mod cameras;
pub mod checkpoint;
pub mod fit;
pub mod gpu;
pub mod loss;
pub mod metrics;
pub mod path;
pub mod ply;
pub mod project;
pub mod rasterize;
pub mod reference;
pub mod scene;
pub mod sh;
pub mod splats;
pub mod train;
pub mod video;

pub use camera::SplatCamera;
pub use gpu::Splats;
pub use rasterize::{Atomics, Layout, Rasterizer, Render};
pub use splats::{sh_coeffs, HostSplats, MAX_SH_DEGREE, SH_C0};

/// Tile side in pixels.
pub const TILE: usize = 16;

/// How splats are rendered. The defaults are INRIA's and gsplat's
/// constants; setting the cut-offs to 0 (and `max_alpha` to 1) gives the
/// smooth renderer the finite-difference checks need.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Colour where nothing is drawn (INRIA's default: black).
    pub background: [f32; 3],
    /// Splats at camera depth `<= near` are culled.
    pub near: f32,
    /// Splats at camera depth `>= far` are culled.
    pub far: f32,
    /// Low-pass dilation added to the 2D covariance, pixels² (0.3).
    pub eps2d: f32,
    /// gsplat's antialiased mode: opacity scaled by the dilation's
    /// determinant ratio (Mip-Splatting's 2D filter).
    pub antialiased: bool,
    /// Per-splat alpha cap (0.99).
    pub max_alpha: f32,
    /// Contributions below this alpha are skipped (1/255).
    pub alpha_threshold: f32,
    /// A pixel stops before the splat that takes its transmittance to or
    /// below this (1e-4).
    pub transmittance_min: f32,
    /// SH degree used (`None`: all the splats have).
    pub sh_degree: Option<usize>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            background: [0.0; 3],
            near: 0.01,
            far: 1e10,
            eps2d: 0.3,
            antialiased: false,
            max_alpha: 0.99,
            alpha_threshold: 1.0 / 255.0,
            transmittance_min: 1e-4,
            sh_degree: None,
        }
    }
}
