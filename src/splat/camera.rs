//! The camera a splat scene is rendered through: a pinhole with gsplat's and
//! COLMAP's pixel convention, and a world-to-camera transform.

use glam::{DMat3, DVec3};

use crate::geometry::{Camera, ImageSize, Pose};

/// A pinhole camera for splatting. Pixel `(column j, row i)` covers
/// `[j, j+1) x [i, i+1)`, its centre at `(j + 0.5, i + 0.5)`: gsplat's,
/// INRIA's and COLMAP's convention. OpenCV and TUM calibrations put the top-left
/// pixel's centre at (0, 0) instead; [`SplatCamera::from_camera`] converts
/// (half a pixel costs about 10 dB on a sharp scene).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplatCamera {
    /// Image size.
    pub size: ImageSize,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels, corner convention.
    pub cx: f64,
    /// Principal point y, pixels, corner convention.
    pub cy: f64,
    /// World-to-camera rotation (OpenCV axes: x right, y down, z forward).
    pub rotation: DMat3,
    /// World-to-camera translation: `p_cam = rotation * p_world + translation`.
    pub translation: DVec3,
}

impl SplatCamera {
    /// The camera of `intrinsics` (OpenCV convention, distortion ignored:
    /// undistort distorted frames first) at the camera-to-world `pose`.
    pub fn from_camera(intrinsics: &Camera, pose: &Pose) -> Self {
        let rotation = pose.rotation.transpose();
        Self {
            size: ImageSize::new(intrinsics.width as usize, intrinsics.height as usize),
            fx: intrinsics.fx,
            fy: intrinsics.fy,
            cx: intrinsics.cx + 0.5,
            cy: intrinsics.cy + 0.5,
            rotation,
            translation: -(rotation * pose.translation),
        }
    }

    /// The camera centre in the world.
    pub fn centre(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// The camera-to-world pose.
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: self.rotation.transpose(),
            translation: self.centre(),
        }
    }

    /// The same camera on an image `factor` times smaller per side (rounded
    /// up, as INRIA's loader does); intrinsics scale with the image.
    pub fn downscaled(&self, factor: usize) -> Self {
        let f = factor.max(1);
        let size = ImageSize::new(self.size.width.div_ceil(f), self.size.height.div_ceil(f));
        let (sx, sy) = (
            size.width as f64 / self.size.width as f64,
            size.height as f64 / self.size.height as f64,
        );
        Self {
            size,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..*self
        }
    }
}
