//! Where splats start: promoted to an SH degree, or, without a point
//! cloud, scattered in the training cameras' frusta.

use glam::DVec3;

use crate::seeded::{splitmix64, unit_f32};
use crate::splat::{HostSplats, SplatCamera};

/// `splats` with SH coefficients up to `degree` (new ones 0, extra dropped).
pub fn with_degree(splats: &HostSplats, degree: usize) -> HostSplats {
    let (k0, k1) = (
        crate::splat::sh_coeffs(splats.sh_degree),
        crate::splat::sh_coeffs(degree),
    );
    let mut sh = Vec::with_capacity(splats.len() * k1 * 3);
    for i in 0..splats.len() {
        let row = &splats.sh[i * k0 * 3..(i + 1) * k0 * 3];
        for k in 0..k1 {
            if k < k0 {
                sh.extend_from_slice(&row[3 * k..3 * k + 3]);
            } else {
                sh.extend_from_slice(&[0.0; 3]);
            }
        }
    }
    HostSplats {
        sh_degree: degree,
        sh,
        ..splats.clone()
    }
}

/// `count` splats at random points inside the cameras' frusta (depth
/// uniform up to twice the extent), grey, when no point cloud is given.
pub fn random_in_frusta(
    cameras: &[SplatCamera],
    count: usize,
    extent: f32,
    seed: u64,
) -> HostSplats {
    let mut points = Vec::with_capacity(count);
    for k in 0..count as u64 {
        let c = &cameras[(splitmix64(seed, 4 * k) % cameras.len().max(1) as u64) as usize];
        let u = unit_f32(seed, 4 * k + 1) as f64 * c.size.width as f64;
        let v = unit_f32(seed, 4 * k + 2) as f64 * c.size.height as f64;
        let z = (0.05 + unit_f32(seed, 4 * k + 3) as f64 * 2.0) * extent as f64;
        let p = DVec3::new((u - c.cx) / c.fx * z, (v - c.cy) / c.fy * z, z);
        let world = c.rotation.transpose() * (p - c.translation);
        points.push((world, [0.5f32; 3]));
    }
    HostSplats::from_points(&points, 0)
}
