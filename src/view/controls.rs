//! Fly and orbit camera controls, as SuperSplat's and most splat viewers':
//! in fly mode the camera turns in place (mouse look) and moves along its
//! own axes (WASD, Q/E down/up); in orbit mode a drag turns it about a
//! target it keeps looking at, the wheel zooms towards the target, and a
//! double click makes the surface under the cursor the new target. Poses
//! are camera-to-world with OpenCV axes (x right, y down, z forward); yaw
//! turns about the scene's "up", which reconstructions do not fix, so it is
//! taken from the training cameras.

use glam::{DMat3, DVec3};

use crate::geometry::Pose;

/// What the mouse does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlMode {
    /// The camera turns in place and flies.
    Fly,
    /// The camera turns about its target.
    Orbit,
}

/// Movement along the camera's own axes, each component in -1..=1 (keys held).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// +1: right (D), -1: left (A).
    pub right: f64,
    /// +1: down (Q), -1: up (E).
    pub down: f64,
    /// +1: forward (W), -1: back (S).
    pub forward: f64,
}

/// A camera driven by mouse and keys.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraController {
    /// Camera-to-world pose.
    pub pose: Pose,
    /// The point orbit turns about and zoom moves towards.
    pub target: DVec3,
    /// Unit vector yaw turns about.
    pub up: DVec3,
    /// What the mouse does.
    pub mode: ControlMode,
    /// Flying speed, scene units per second.
    pub speed: f64,
    /// Radians per pixel of mouse movement.
    pub look_rate: f64,
}

/// Closest the view direction may come to `up` (or its opposite), radians:
/// past it yaw would spin about the view axis.
const MIN_POLAR: f64 = 0.02;

impl CameraController {
    /// A controller at `pose` looking at `target` (which it keeps at the
    /// distance along its view axis) with `up` for yaw.
    pub fn new(pose: Pose, target: DVec3, up: DVec3, speed: f64) -> Self {
        Self {
            pose,
            target,
            up: up.normalize_or(DVec3::NEG_Y),
            mode: ControlMode::Fly,
            speed,
            look_rate: 0.004,
        }
    }

    /// A controller at the first of `poses` (camera-to-world), with `up`
    /// the mean image-up (-y) of all of them, speed a fifth of their extent
    /// per second, and the target ahead of the first camera at the distance
    /// of the cameras' centroid (1 unit for a single camera).
    pub fn for_cameras(poses: &[Pose]) -> Self {
        let Some(first) = poses.first() else {
            let origin = Pose {
                rotation: DMat3::IDENTITY,
                translation: DVec3::ZERO,
            };
            return Self::new(origin, DVec3::Z, DVec3::NEG_Y, 1.0);
        };
        let up: DVec3 = poses.iter().map(|p| -p.rotation.col(1)).sum();
        let centroid: DVec3 =
            poses.iter().map(|p| p.translation).sum::<DVec3>() / poses.len() as f64;
        let extent = poses
            .iter()
            .map(|p| (p.translation - centroid).length())
            .fold(0.0, f64::max);
        let scale = if extent > 0.0 { extent } else { 1.0 };
        let forward = first.rotation.col(2);
        let ahead = (centroid - first.translation).dot(forward);
        let distance = if ahead > 1e-3 * scale { ahead } else { scale };
        Self::new(
            *first,
            first.translation + forward * distance,
            up,
            0.2 * scale.max(1e-3),
        )
    }

    /// The view direction (camera z in the world).
    pub fn forward(&self) -> DVec3 {
        self.pose.rotation.col(2)
    }

    /// Jumps to `pose`, keeping the target's distance along the new view axis.
    pub fn set_pose(&mut self, pose: Pose) {
        let distance = (self.target - self.pose.translation).length().max(1e-6);
        self.pose = pose;
        self.target = pose.translation + self.forward() * distance;
    }

    /// Moves along the camera's axes for `dt` seconds at `speed * boost`;
    /// the target moves with the camera.
    pub fn fly(&mut self, m: Motion, dt: f64, boost: f64) {
        let r = self.pose.rotation;
        let step = (r.col(0) * m.right + r.col(1) * m.down + r.col(2) * m.forward)
            * (self.speed * boost * dt);
        self.pose.translation += step;
        self.target += step;
    }

    /// Turns by a mouse movement of (`dx`, `dy`) pixels: in fly mode in
    /// place (right turns right, down looks down), in orbit mode about the
    /// target (the scene follows the drag).
    pub fn look(&mut self, dx: f64, dy: f64) {
        let (yaw, pitch) = (-dx * self.look_rate, -dy * self.look_rate);
        match self.mode {
            ControlMode::Fly => {
                let rotation = self.turned(yaw, pitch);
                let distance = (self.target - self.pose.translation).length().max(1e-6);
                self.pose.rotation = rotation;
                self.target = self.pose.translation + rotation.col(2) * distance;
            }
            ControlMode::Orbit => {
                // Turning the camera by (yaw, pitch) and carrying its centre
                // round the target by the same rotation keeps the target on
                // the view axis at the same distance; the view turning right
                // as the camera swings left makes the scene follow the drag.
                let rotation = self.turned(yaw, pitch);
                let delta = rotation * self.pose.rotation.transpose();
                self.pose.translation = self.target + delta * (self.pose.translation - self.target);
                self.pose.rotation = rotation;
            }
        }
    }

    /// The camera's rotation after a yaw about `up` and a pitch about its
    /// own x axis, the pitch limited to keep away from `up`.
    fn turned(&self, yaw: f64, pitch: f64) -> DMat3 {
        let r = self.pose.rotation;
        let polar = r.col(2).dot(self.up).clamp(-1.0, 1.0).acos();
        // Positive pitch (about +x) lifts the view towards -y, i.e. towards
        // up: the polar angle becomes `polar - pitch`, kept in [MIN, π - MIN].
        let pitch = pitch.clamp(
            polar - (std::f64::consts::PI - MIN_POLAR),
            polar - MIN_POLAR,
        );
        let pitched = r * DMat3::from_axis_angle(DVec3::X, pitch);
        let turned = DMat3::from_axis_angle(self.up, yaw) * pitched;
        orthonormalised(turned)
    }

    /// Moves towards the target (`steps > 0`) or away, 10 % of the distance per step.
    pub fn zoom(&mut self, steps: f64) {
        let offset = self.pose.translation - self.target;
        let scaled = offset * 0.9f64.powf(steps);
        if scaled.length() > 1e-6 {
            self.pose.translation = self.target + scaled;
        }
    }

    /// Makes `point` the target and turns the camera to look at it.
    pub fn focus(&mut self, point: DVec3) {
        if (point - self.pose.translation).length() < 1e-9 {
            return;
        }
        self.target = point;
        self.pose = Pose::look_at(self.pose.translation, point, self.up);
    }
}

/// The rotation nearest `m` (Gram-Schmidt on its columns), so that rounding
/// does not accumulate over thousands of mouse events.
fn orthonormalised(m: DMat3) -> DMat3 {
    let z = m.col(2).normalize();
    let x = (m.col(0) - z * z.dot(m.col(0))).normalize();
    DMat3::from_cols(x, z.cross(x), z)
}
