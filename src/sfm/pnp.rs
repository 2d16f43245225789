//! Registering a frame on known 3D points: the perspective-three-point
//! solutions (Grunert's, as reviewed by Haralick et al. 1994) inside
//! RANSAC on the reprojection error, then Gauss-Newton on the inliers'
//! reprojection error (Huber-weighted).

use glam::{DMat3, DVec2, DVec3};

use super::linalg::{real_roots, svd3};
use super::ransac::{ransac_trials, Ransac};
use super::triangulate::reprojection2;
use super::View;
use crate::seeded::splitmix64;

/// Polynomials as coefficient vectors, lowest degree first.
fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn add(a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, x) in a.iter().enumerate() {
        out[i] += x;
    }
    for (i, y) in b.iter().enumerate() {
        out[i] += s * y;
    }
    out
}

/// The rigid transform `y ≈ R x + t` of point pairs (Kabsch).
pub fn align(x: &[DVec3], y: &[DVec3]) -> Option<View> {
    let n = x.len() as f64;
    let cx = x.iter().sum::<DVec3>() / n;
    let cy = y.iter().sum::<DVec3>() / n;
    let mut h = DMat3::ZERO;
    for (p, q) in x.iter().zip(y) {
        let (p, q) = (*p - cx, *q - cy);
        h += DMat3::from_cols(p * q.x, p * q.y, p * q.z);
    }
    // h = Σ p qᵀ = U S Vᵀ; R = V D Uᵀ.
    let (u, _, v) = svd3(h)?;
    let d = (v * u.transpose()).determinant().signum();
    let r = v * DMat3::from_diagonal(DVec3::new(1.0, 1.0, d)) * u.transpose();
    Some(View { r, t: cy - r * cx })
}

/// The camera poses (world to camera) that see the world points `x` along
/// the unit bearings `f`: up to four.
pub fn p3p(f: [DVec3; 3], x: [DVec3; 3]) -> Vec<View> {
    let a2 = (x[1] - x[2]).length_squared();
    let b2 = (x[0] - x[2]).length_squared();
    let c2 = (x[0] - x[1]).length_squared();
    if a2 < 1e-18 || b2 < 1e-18 || c2 < 1e-18 {
        return Vec::new();
    }
    let (ca, cb, cg) = (f[1].dot(f[2]), f[0].dot(f[2]), f[0].dot(f[1]));
    // Distances s₂ = u s₁, s₃ = v s₁ along the rays; the two law-of-cosines
    // equations through b² give u = N(v) / D(v), and substituting it into
    // c²'s gives a quartic in v.
    let k = (a2 - c2) / b2;
    let num = [1.0 + k, -2.0 * k * cb, k - 1.0];
    let den = [2.0 * cg, -2.0 * ca];
    let q = c2 / b2;
    let rest = [1.0 - q, 2.0 * q * cb, -q];
    let quartic = add(
        &add(&mul(&num, &num), &mul(&mul(&num, &den), &[1.0]), -2.0 * cg),
        &mul(&mul(&den, &den), &rest),
        1.0,
    );
    let mut out = Vec::new();
    for v in real_roots(&quartic) {
        let d = den[0] + den[1] * v;
        if d.abs() < 1e-12 {
            continue;
        }
        let u = (num[0] + num[1] * v + num[2] * v * v) / d;
        let s1sq = b2 / (1.0 + v * v - 2.0 * v * cb);
        if s1sq.is_nan() || s1sq <= 0.0 || u <= 0.0 || v <= 0.0 {
            continue;
        }
        let s1 = s1sq.sqrt();
        let cam = [s1 * f[0], u * s1 * f[1], v * s1 * f[2]];
        if let Some(view) = align(&x, &cam) {
            out.push(view);
        }
    }
    out
}

/// A frame's pose on 2D-3D correspondences, with its inliers.
#[derive(Clone, Debug)]
pub struct PnpFit {
    /// World to camera.
    pub view: View,
    /// Which correspondences reproject within the threshold.
    pub inliers: Vec<bool>,
    /// How many.
    pub count: usize,
}

fn classify(view: &View, n: &[DVec2], x: &[DVec3], t2: f64) -> (Vec<bool>, usize) {
    let inl: Vec<bool> = n
        .iter()
        .zip(x)
        .map(|(n, x)| reprojection2(view, *x, *n) <= t2)
        .collect();
    let count = inl.iter().filter(|&&b| b).count();
    (inl, count)
}

/// The pose that sees the world points `x` at the normalised points `n`:
/// P3P RANSAC on the reprojection error, then [`refine`] on the inliers
/// and a last classification. `None` below 4 correspondences or without
/// a model.
pub fn ransac_pnp(n: &[DVec2], x: &[DVec3], r: &Ransac) -> Option<PnpFit> {
    let m = n.len();
    if m < 4 {
        return None;
    }
    let t2 = r.threshold * r.threshold;
    let bearing = |p: DVec2| p.extend(1.0).normalize();
    let mut best: Option<PnpFit> = None;
    let (mut draw, mut trials, mut done) = (0u64, r.max_iterations, 0);
    while done < trials {
        done += 1;
        let mut idx = [0usize; 3];
        let mut k = 0;
        while k < 3 {
            let c = (splitmix64(r.seed, draw) % m as u64) as usize;
            draw += 1;
            if !idx[..k].contains(&c) {
                idx[k] = c;
                k += 1;
            }
        }
        for view in p3p(idx.map(|i| bearing(n[i])), idx.map(|i| x[i])) {
            let (inliers, count) = classify(&view, n, x, t2);
            if best.as_ref().is_none_or(|b| count > b.count) {
                trials = ransac_trials(
                    count as f64 / m as f64,
                    3,
                    r.confidence,
                    30,
                    r.max_iterations,
                );
                best = Some(PnpFit {
                    view,
                    inliers,
                    count,
                });
            }
        }
    }
    let mut best = best?;
    for _ in 0..2 {
        let view = refine(&best.view, n, x, &best.inliers, r.threshold);
        let (inliers, count) = classify(&view, n, x, t2);
        if count < best.count {
            break;
        }
        best = PnpFit {
            view,
            inliers,
            count,
        };
    }
    Some(best)
}

/// Gauss-Newton on the reprojection error of the `used` correspondences,
/// Huber-weighted beyond `huber` (normalised units), from `start`.
pub fn refine(start: &View, n: &[DVec2], x: &[DVec3], used: &[bool], huber: f64) -> View {
    let mut view = *start;
    let cost = |v: &View| -> f64 {
        n.iter()
            .zip(x)
            .zip(used)
            .filter(|(_, &u)| u)
            .map(|((n, x), _)| {
                let e = reprojection2(v, *x, *n).sqrt();
                if e <= huber {
                    0.5 * e * e
                } else {
                    huber * (e - 0.5 * huber)
                }
            })
            .sum()
    };
    let mut current = cost(&view);
    for _ in 0..10 {
        let mut h = [[0.0f64; 6]; 6];
        let mut g = [0.0f64; 6];
        for ((n, x), _) in n.iter().zip(x).zip(used).filter(|(_, &u)| u) {
            let rx = view.r * *x;
            let p = rx + view.t;
            if p.z <= 1e-9 {
                continue;
            }
            let iz = 1.0 / p.z;
            let res = DVec2::new(p.x * iz - n.x, p.y * iz - n.y);
            let e = res.length();
            let w = if e <= huber { 1.0 } else { huber / e };
            // d(proj)/dp, and dp/d(ω, t) for R ← exp(ω) R: −[R x]ₓ and I.
            let jp = [[iz, 0.0, -p.x * iz * iz], [0.0, iz, -p.y * iz * iz]];
            let dp: [[f64; 6]; 3] = [
                [0.0, rx.z, -rx.y, 1.0, 0.0, 0.0],
                [-rx.z, 0.0, rx.x, 0.0, 1.0, 0.0],
                [rx.y, -rx.x, 0.0, 0.0, 0.0, 1.0],
            ];
            for (row, r) in jp.iter().zip([res.x, res.y]) {
                let j: [f64; 6] = std::array::from_fn(|c| (0..3).map(|k| row[k] * dp[k][c]).sum());
                for a in 0..6 {
                    g[a] += w * j[a] * r;
                    for b in 0..6 {
                        h[a][b] += w * j[a] * j[b];
                    }
                }
            }
        }
        for (a, row) in h.iter_mut().enumerate() {
            row[a] += 1e-9 * (1.0 + row[a]);
        }
        let Some(step) = solve6(h, g) else { break };
        let omega = DVec3::new(-step[0], -step[1], -step[2]);
        let angle = omega.length();
        let rot = if angle > 0.0 {
            DMat3::from_axis_angle(omega / angle, angle)
        } else {
            DMat3::IDENTITY
        };
        // p = exp(ω) R x + t: the rotation turns the points, not t.
        let next = View {
            r: rot * view.r,
            t: view.t - DVec3::new(step[3], step[4], step[5]),
        };
        let c = cost(&next);
        if c > current {
            break;
        }
        let small = angle < 1e-12 && step[3..].iter().all(|s| s.abs() < 1e-12);
        view = next;
        current = c;
        if small {
            break;
        }
    }
    view
}

/// Solves the symmetric positive definite 6 × 6 system `h s = g`.
#[allow(clippy::needless_range_loop)]
fn solve6(mut h: [[f64; 6]; 6], mut g: [f64; 6]) -> Option<[f64; 6]> {
    for c in 0..6 {
        let p = (c..6).max_by(|&i, &j| h[i][c].abs().total_cmp(&h[j][c].abs()))?;
        if h[p][c].abs() < 1e-300 {
            return None;
        }
        h.swap(c, p);
        g.swap(c, p);
        for r in c + 1..6 {
            let f = h[r][c] / h[c][c];
            for k in c..6 {
                h[r][k] -= f * h[c][k];
            }
            g[r] -= f * g[c];
        }
    }
    let mut s = [0.0; 6];
    for c in (0..6).rev() {
        let mut v = g[c];
        for k in c + 1..6 {
            v -= h[c][k] * s[k];
        }
        s[c] = v / h[c][c];
    }
    s.iter().all(|v| v.is_finite()).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> View {
        View {
            r: DMat3::from_euler(glam::EulerRot::YXZ, 0.3, -0.1, 0.05),
            t: DVec3::new(0.2, -0.1, 0.5),
        }
    }

    #[test]
    fn roots_of_a_quartic() {
        // (x − 1)(x + 2)(x − 0.5)(x² … ) = (x−1)(x+2)(x−0.5)(x−3)
        let p = mul(
            &mul(&[-1.0, 1.0], &[2.0, 1.0]),
            &mul(&[-0.5, 1.0], &[-3.0, 1.0]),
        );
        let mut r = real_roots(&p);
        r.sort_by(f64::total_cmp);
        let want = [-2.0, 0.5, 1.0, 3.0];
        assert_eq!(r.len(), 4);
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{r:?}");
        }
    }

    #[test]
    fn p3p_has_the_true_pose_among_its_solutions() {
        let truth = pose();
        let xs = [
            DVec3::new(0.5, 0.2, 4.0),
            DVec3::new(-0.7, 0.4, 5.0),
            DVec3::new(0.1, -0.6, 3.5),
        ];
        let f = xs.map(|x| truth.apply(x).normalize());
        let sols = p3p(f, xs);
        assert!(!sols.is_empty());
        let err = sols
            .iter()
            .map(|v| {
                (v.r - truth.r)
                    .to_cols_array()
                    .iter()
                    .map(|d| d.abs())
                    .sum::<f64>()
                    + (v.t - truth.t).length()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(err < 1e-8, "{err:e} over {} solutions", sols.len());
    }

    #[test]
    fn ransac_pnp_refuses_outliers_and_refines() {
        let truth = pose();
        let (mut n, mut xs) = (Vec::new(), Vec::new());
        for i in 0..60u64 {
            let u = |k: u64| splitmix64(i, k) as f64 / u64::MAX as f64 - 0.5;
            let x = DVec3::new(3.0 * u(0), 2.0 * u(1), 5.0 + 2.0 * u(2));
            let p = truth.apply(x);
            let mut q = p.truncate() / p.z + DVec2::new(1e-4 * u(3), 1e-4 * u(4));
            if i % 5 == 0 {
                q += DVec2::new(0.05, -0.03); // a slid track
            }
            n.push(q);
            xs.push(x);
        }
        let fit = ransac_pnp(
            &n,
            &xs,
            &Ransac {
                threshold: 4e-3,
                max_iterations: 200,
                confidence: 0.999,
                seed: 5,
            },
        )
        .unwrap();
        assert_eq!(fit.count, 48);
        assert!((0..60).all(|i| fit.inliers[i] == (i % 5 != 0)));
        let err = (fit.view.t - truth.t).length();
        assert!(err < 1e-3, "{err}");
    }
}
