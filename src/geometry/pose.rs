//! Rigid camera poses and similarity transforms (OpenCV camera axes: x
//! right, y down, z forward).

use glam::{DMat3, DVec3};

/// A rigid camera-to-world pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation (camera to world).
    pub rotation: DMat3,
    /// Camera centre in the world.
    pub translation: DVec3,
}

impl Pose {
    /// A camera at `eye` looking at `target` (OpenCV axes: x right, y down,
    /// z forward), with image "up" (−y) towards `up`.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> Pose {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        Pose {
            rotation: DMat3::from_cols(x, z.cross(x), z),
            translation: eye,
        }
    }

    /// `self⁻¹ · other`: `other` expressed in `self`'s frame.
    pub fn relative_to(&self, other: &Pose) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt * other.rotation,
            translation: rt * (other.translation - self.translation),
        }
    }

    /// Rotation angle in degrees (0..=180), from sin and cos together so
    /// small angles keep full precision (acos of the trace alone does not).
    pub fn angle_deg(&self) -> f64 {
        let r = &self.rotation;
        let axis = DVec3::new(
            r.y_axis.z - r.z_axis.y,
            r.z_axis.x - r.x_axis.z,
            r.x_axis.y - r.y_axis.x,
        );
        let cos = 0.5 * (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0);
        (0.5 * axis.length()).atan2(cos).to_degrees()
    }
}

/// A similarity transform mapping frame coordinates to world coordinates: `x_w = s R p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    /// Scale `s > 0`.
    pub scale: f64,
    /// Rotation `R` in SO(3).
    pub rotation: DMat3,
    /// Translation `t`.
    pub translation: DVec3,
}

impl Sim3 {
    /// Maps a point from frame to world coordinates.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p * self.scale + self.translation
    }
}

impl Sim3 {
    /// The rigid part as a camera-to-world pose. SIM-Sync solves one Sim(3)
    /// per frame, mapping that frame's lifted points (camera coordinates)
    /// into the world; its scale absorbs the frame's depth scale, so the
    /// camera itself is `R`, `t`.
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: self.rotation,
            translation: self.translation,
        }
    }
}
