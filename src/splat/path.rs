//! A smooth camera path through a sequence of poses, for fly-through videos:
//! positions on a centripetal-free uniform Catmull-Rom spline, rotations
//! slerped between neighbours.

use glam::{DQuat, DVec3};

use crate::geometry::Pose;

/// `frames` poses along a smooth path through `keys` (in order), the first
/// and last at the first and last key.
pub fn fly_through(keys: &[Pose], frames: usize) -> Vec<Pose> {
    match keys.len() {
        0 => return Vec::new(),
        1 => return vec![keys[0]; frames],
        _ => {}
    }
    let pos: Vec<DVec3> = keys.iter().map(|p| p.translation).collect();
    let mut rot: Vec<DQuat> = keys
        .iter()
        .map(|p| DQuat::from_mat3(&p.rotation).normalize())
        .collect();
    // Keep neighbouring quaternions in one hemisphere so slerp takes the short way.
    for i in 1..rot.len() {
        if rot[i].dot(rot[i - 1]) < 0.0 {
            rot[i] = -rot[i];
        }
    }
    let segments = (keys.len() - 1) as f64;
    (0..frames)
        .map(|f| {
            let s = if frames > 1 {
                f as f64 / (frames - 1) as f64 * segments
            } else {
                0.0
            };
            let i = (s.floor() as usize).min(keys.len() - 2);
            let t = s - i as f64;
            let p = |k: isize| pos[k.clamp(0, pos.len() as isize - 1) as usize];
            let (p0, p1, p2, p3) = (
                p(i as isize - 1),
                p(i as isize),
                p(i as isize + 1),
                p(i as isize + 2),
            );
            let (t2, t3) = (t * t, t * t * t);
            let translation = 0.5
                * ((2.0 * p1)
                    + (p2 - p0) * t
                    + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t2
                    + (3.0 * p1 - p0 - 3.0 * p2 + p3) * t3);
            Pose {
                rotation: glam::DMat3::from_quat(rot[i].slerp(rot[i + 1], t)),
                translation,
            }
        })
        .collect()
}
