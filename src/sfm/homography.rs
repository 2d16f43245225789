//! The homography check of the initial pair: how many correspondences one
//! plane-induced (or pure-rotation) homography explains, by four-point
//! RANSAC on undistorted normalised points, `b ~ H a`.

use glam::{DMat3, DVec2};

use super::linalg::smallest_eigenvector;
use super::ransac::{ransac_trials, sample, Ransac};
use super::two_view::from_rows;

/// The homography `b ~ H a` of four correspondences (direct linear transform).
fn homography4(a: &[DVec2; 4], b: &[DVec2; 4]) -> Option<DMat3> {
    let mut ata = [[0.0f64; 9]; 9];
    for (p, q) in a.iter().zip(b) {
        let rows = [
            [-p.x, -p.y, -1.0, 0.0, 0.0, 0.0, q.x * p.x, q.x * p.y, q.x],
            [0.0, 0.0, 0.0, -p.x, -p.y, -1.0, q.y * p.x, q.y * p.y, q.y],
        ];
        for r in rows {
            for i in 0..9 {
                for j in 0..9 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
    }
    Some(from_rows(&smallest_eigenvector(&ata)?))
}

/// How many of `a ↔ b` one homography explains within `r.threshold`
/// (transfer error in the second view), by four-point RANSAC: a pair whose
/// essential inliers a homography explains nearly as well has too little
/// parallax (or sees a plane) to start a reconstruction from.
pub fn homography_inliers(a: &[DVec2], b: &[DVec2], r: &Ransac) -> usize {
    let n = a.len();
    if n < 4 {
        return n;
    }
    let t2 = r.threshold * r.threshold;
    let (mut best, mut draw, mut trials, mut done) = (0, 0u64, r.max_iterations, 0);
    while done < trials {
        done += 1;
        let idx = sample::<4>(n, r.seed ^ 0x4842, &mut draw);
        let Some(h) = homography4(&idx.map(|i| a[i]), &idx.map(|i| b[i])) else {
            continue;
        };
        let count = (0..n)
            .filter(|&i| {
                let p = h * a[i].extend(1.0);
                p.z.abs() > 1e-12 && ((p.truncate() / p.z) - b[i]).length_squared() <= t2
            })
            .count();
        if count > best {
            best = count;
            trials = ransac_trials(
                count as f64 / n as f64,
                4,
                r.confidence,
                50,
                r.max_iterations,
            );
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded::splitmix64;
    use glam::DVec3;

    /// 50 points seen from two views, on a wall at depth 5 or spread in depth.
    fn views(flat: bool) -> (Vec<DVec2>, Vec<DVec2>) {
        let u = |i: u64| (splitmix64(9, i) as f64 / u64::MAX as f64) * 2.0 - 1.0;
        let r = DMat3::from_rotation_y(0.1);
        let t = DVec3::new(0.5, 0.0, 0.1);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for i in 0..50 {
            let z = if flat { 5.0 } else { 4.0 + 2.0 * u(200 + i) };
            let x = DVec3::new(2.0 * u(2 * i), 1.5 * u(2 * i + 1), z);
            let y = r * x + t;
            a.push(x.truncate() / x.z);
            b.push(y.truncate() / y.z);
        }
        (a, b)
    }

    #[test]
    fn a_plane_is_explained_by_a_homography_and_depth_is_not() {
        let ransac = Ransac {
            threshold: 1e-4,
            max_iterations: 200,
            confidence: 0.999,
            seed: 1,
        };
        let (a, b) = views(true);
        assert_eq!(homography_inliers(&a, &b, &ransac), 50);
        let (a, b) = views(false);
        assert!(homography_inliers(&a, &b, &ransac) < 20);
    }
}
