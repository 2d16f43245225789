//! Triangulation of one track from its registered views: the linear
//! (DLT) solution over every view, then the checks that decide whether the
//! point is kept — in front of every camera, reprojected within a few
//! pixels everywhere, and seen under a large enough angle that its depth
//! is determined (a point seen along nearly parallel rays has a depth the
//! noise decides).

use glam::{DVec2, DVec3};

use super::linalg::smallest_eigenvector;
use super::View;

/// The point whose projections are the normalised `(view, point)` pairs,
/// by the direct linear transform; `None` with fewer than two views or at
/// infinity.
pub fn triangulate(views: &[(View, DVec2)]) -> Option<DVec3> {
    if views.len() < 2 {
        return None;
    }
    let mut ata = [[0.0f64; 4]; 4];
    for (v, n) in views {
        // Rows of P = [R | t]: u·P₃ − P₁ and v·P₃ − P₂.
        let row = |k: usize| [v.r.row(k).x, v.r.row(k).y, v.r.row(k).z, v.t[k]];
        let (p1, p2, p3) = (row(0), row(1), row(2));
        for r in [
            std::array::from_fn::<f64, 4, _>(|i| n.x * p3[i] - p1[i]),
            std::array::from_fn::<f64, 4, _>(|i| n.y * p3[i] - p2[i]),
        ] {
            for i in 0..4 {
                for j in 0..4 {
                    ata[i][j] += r[i] * r[j];
                }
            }
        }
    }
    let x = smallest_eigenvector(&ata)?;
    if x[3].abs() < 1e-12 {
        return None;
    }
    let p = DVec3::new(x[0], x[1], x[2]) / x[3];
    p.is_finite().then_some(p)
}

/// The largest angle, in degrees, between the rays from the camera
/// centres `centres` to `x`.
pub fn max_angle_deg(x: DVec3, centres: &[DVec3]) -> f64 {
    let rays: Vec<DVec3> = centres
        .iter()
        .filter_map(|c| (x - *c).try_normalize())
        .collect();
    let mut min_cos = 1.0f64;
    // The extreme views decide the angle; beyond a few dozen rays the
    // quadratic scan samples.
    let step = (rays.len() / 24).max(1);
    for i in (0..rays.len()).step_by(step) {
        for j in (i + 1..rays.len()).step_by(step) {
            min_cos = min_cos.min(rays[i].dot(rays[j]));
        }
        if let Some(last) = rays.last() {
            min_cos = min_cos.min(rays[i].dot(*last));
        }
    }
    min_cos.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The squared reprojection error of `x` in `view` against the normalised
/// point `n`; infinite behind the camera.
pub fn reprojection2(view: &View, x: DVec3, n: DVec2) -> f64 {
    let p = view.apply(x);
    if p.z <= 1e-12 {
        return f64::INFINITY;
    }
    (p.truncate() / p.z - n).length_squared()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    #[test]
    fn three_views_give_the_point_back() {
        let x = DVec3::new(0.3, -0.2, 5.0);
        let views: Vec<(View, DVec2)> = [0.0, 0.4, -0.5]
            .iter()
            .map(|&s| {
                let v = View {
                    r: DMat3::from_rotation_y(0.05 * s),
                    t: DVec3::new(s, 0.1 * s, 0.0),
                };
                let p = v.apply(x);
                (v, p.truncate() / p.z)
            })
            .collect();
        let y = triangulate(&views).unwrap();
        assert!((y - x).length() < 1e-9, "{y}");
        for (v, n) in &views {
            assert!(reprojection2(v, y, *n) < 1e-20);
        }
        let centres: Vec<DVec3> = views.iter().map(|(v, _)| v.centre()).collect();
        // Baseline 0.9 at 5 m: about 10.3°.
        let angle = max_angle_deg(x, &centres);
        assert!((angle - 10.3).abs() < 0.3, "{angle}");
    }
}
