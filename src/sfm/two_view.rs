//! Two-view geometry on undistorted normalised image points: the essential
//! matrix (Stewénius's five-point minimal solver inside RANSAC, then an
//! eight-point least-squares refit on the inliers) and its decomposition
//! into a relative pose. The homography check (homography.rs) tells a
//! plane or a pure rotation (which an essential matrix fits as well, badly
//! conditioned) from real parallax.
//!
//! Conventions: `a[i] ↔ b[i]` are the same track on the first and the
//! second view, `bᵀ E a = 0`, and a relative pose `(R, t)` maps first-view
//! coordinates to second-view ones, `x_b = R x_a + t`, so `E = [t]ₓ R`.

use faer::Mat;
use glam::{DMat3, DVec2, DVec3};

use super::linalg::{smallest_eigenvector, svd3};
use super::ransac::{ransac_trials, sample, Ransac};
use super::triangulate::triangulate;
use super::View;

/// The row of `bᵀ E a = 0` in the row-major entries of `E`.
fn epipolar_row(a: DVec2, b: DVec2) -> [f64; 9] {
    [
        b.x * a.x,
        b.x * a.y,
        b.x,
        b.y * a.x,
        b.y * a.y,
        b.y,
        a.x,
        a.y,
        1.0,
    ]
}

/// A 3 × 3 matrix from its row-major entries.
pub(super) fn from_rows(e: &[f64]) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(e[0], e[3], e[6]),
        DVec3::new(e[1], e[4], e[7]),
        DVec3::new(e[2], e[5], e[8]),
    )
}

/// The nearest essential matrix (singular values `1, 1, 0`) to `m`.
fn to_essential(m: DMat3) -> Option<DMat3> {
    let (u, _, v) = svd3(m)?;
    Some(u * DMat3::from_diagonal(DVec3::new(1.0, 1.0, 0.0)) * v.transpose())
}

/// The rank-2 matrix of ≥ 8 correspondences in the least-squares sense
/// (`bᵀ M a = 0`, the smallest singular value zeroed, the other two kept):
/// the linear epipolar fit. Lifting's two-view check uses it as it is —
/// on the small baselines of consecutive frames, forcing the two singular
/// values equal on a noisy 8-point sample rejects good points.
pub fn eight_point_rank2(a: &[DVec2], b: &[DVec2]) -> Option<DMat3> {
    if a.len() < 8 {
        return None;
    }
    let mut ata = [[0.0f64; 9]; 9];
    for (&p, &q) in a.iter().zip(b) {
        let r = epipolar_row(p, q);
        for i in 0..9 {
            for j in 0..9 {
                ata[i][j] += r[i] * r[j];
            }
        }
    }
    let (u, s, v) = svd3(from_rows(&smallest_eigenvector(&ata)?))?;
    Some(u * DMat3::from_diagonal(DVec3::new(s.x, s.y, 0.0)) * v.transpose())
}

/// The essential matrix of ≥ 8 correspondences in the least-squares sense,
/// projected onto the essential matrices.
pub fn eight_point(a: &[DVec2], b: &[DVec2]) -> Option<DMat3> {
    to_essential(eight_point_rank2(a, b)?)
}

/// Linear, quadratic and cubic polynomials in `(x, y, z)` as products of
/// the variables `v = (x, y, z, 1)`: a linear one by `v_i`, a quadratic one
/// by `v_i v_j`, a cubic one by `v_i v_j v_k` (not reduced: products are
/// then plain index arithmetic).
type Lin = [f64; 4];
type Quad = [[f64; 4]; 4];
type Cubic = [[[f64; 4]; 4]; 4];

fn lin_lin(a: &Lin, b: &Lin) -> Quad {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i] * b[j]))
}

fn quad_lin(q: &Quad, l: &Lin) -> Cubic {
    std::array::from_fn(|i| std::array::from_fn(|j| std::array::from_fn(|k| q[i][j] * l[k])))
}

fn add_quad(acc: &mut Quad, q: &Quad, s: f64) {
    for i in 0..4 {
        for j in 0..4 {
            acc[i][j] += s * q[i][j];
        }
    }
}

fn add_cubic(acc: &mut Cubic, c: &Cubic, s: f64) {
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                acc[i][j][k] += s * c[i][j][k];
            }
        }
    }
}

/// The 20 monomials of degree ≤ 3 as exponents of `(x, y, z)`, in the
/// column order of the elimination: the ten cubic ones first, then the
/// quotient ring's basis `x², xy, xz, y², yz, z², x, y, z, 1`.
const MONOMIALS: [[u8; 3]; 20] = [
    [3, 0, 0],
    [2, 1, 0],
    [2, 0, 1],
    [1, 2, 0],
    [1, 1, 1],
    [1, 0, 2],
    [0, 3, 0],
    [0, 2, 1],
    [0, 1, 2],
    [0, 0, 3],
    [2, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 2, 0],
    [0, 1, 1],
    [0, 0, 2],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [0, 0, 0],
];

/// A cubic as its 20 monomial coefficients (the columns of [`MONOMIALS`]).
#[allow(clippy::needless_range_loop)] // i, j, k are the variables' indices, not positions
fn collect(c: &Cubic) -> [f64; 20] {
    let mut out = [0.0; 20];
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                let mut e = [0u8; 3];
                for v in [i, j, k] {
                    if v < 3 {
                        e[v] += 1;
                    }
                }
                let col = MONOMIALS.iter().position(|m| *m == e).expect("degree ≤ 3");
                out[col] += c[i][j][k];
            }
        }
    }
    out
}

/// The essential matrices (up to ten) through five correspondences: the
/// null space of the five epipolar rows is `E = xX + yY + zZ + W`; the
/// cubic constraints `det E = 0` and `2 E Eᵀ E − tr(E Eᵀ) E = 0` are
/// eliminated into an action matrix for multiplication by `x`, whose real
/// eigenvectors are the solutions (Stewénius, Engels, Nistér 2006).
#[allow(clippy::needless_range_loop)] // index loops read as the matrix algebra
pub fn five_point(a: &[DVec2; 5], b: &[DVec2; 5]) -> Vec<DMat3> {
    let mut q = Mat::<f64>::zeros(9, 9);
    for i in 0..5 {
        let r = epipolar_row(a[i], b[i]);
        for j in 0..9 {
            q[(i, j)] = r[j];
        }
    }
    let Ok(svd) = q.svd() else {
        return Vec::new();
    };
    let s = svd.S().column_vector();
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&i, &j| s[i].total_cmp(&s[j]));
    // The four smallest singular directions span the null space.
    let basis: Vec<[f64; 9]> = order[..4]
        .iter()
        .map(|&k| std::array::from_fn(|i| svd.V()[(i, k)]))
        .collect();
    // E's entries as linear polynomials: coefficients of x, y, z and 1.
    let e: [[Lin; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let k = 3 * r + c;
            [basis[0][k], basis[1][k], basis[2][k], basis[3][k]]
        })
    });
    let mut rows = [[0.0f64; 20]; 10];
    // det E.
    let mut det: Cubic = [[[0.0; 4]; 4]; 4];
    for (p, sign) in [
        ([0, 1, 2], 1.0),
        ([1, 2, 0], 1.0),
        ([2, 0, 1], 1.0),
        ([0, 2, 1], -1.0),
        ([2, 1, 0], -1.0),
        ([1, 0, 2], -1.0),
    ] {
        let t = quad_lin(&lin_lin(&e[0][p[0]], &e[1][p[1]]), &e[2][p[2]]);
        add_cubic(&mut det, &t, sign);
    }
    rows[0] = collect(&det);
    // E Eᵀ and its trace.
    let eet: [[Quad; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let mut acc = [[0.0; 4]; 4];
            for k in 0..3 {
                add_quad(&mut acc, &lin_lin(&e[i][k], &e[j][k]), 1.0);
            }
            acc
        })
    });
    let mut trace = [[0.0; 4]; 4];
    for i in 0..3 {
        add_quad(&mut trace, &eet[i][i], 1.0);
    }
    for i in 0..3 {
        for j in 0..3 {
            let mut acc: Cubic = [[[0.0; 4]; 4]; 4];
            for k in 0..3 {
                add_cubic(&mut acc, &quad_lin(&eet[i][k], &e[k][j]), 2.0);
            }
            add_cubic(&mut acc, &quad_lin(&trace, &e[i][j]), -1.0);
            rows[1 + 3 * i + j] = collect(&acc);
        }
    }
    // Gauss-Jordan on the cubic columns (partial pivoting).
    for c in 0..10 {
        let p = (c..10)
            .max_by(|&i, &j| rows[i][c].abs().total_cmp(&rows[j][c].abs()))
            .expect("rows");
        if rows[p][c].abs() < 1e-12 {
            return Vec::new(); // degenerate sample (collinear or repeated points)
        }
        rows.swap(c, p);
        let pivot = rows[c][c];
        for v in rows[c].iter_mut() {
            *v /= pivot;
        }
        for r in 0..10 {
            if r != c {
                let f = rows[r][c];
                if f != 0.0 {
                    for k in 0..20 {
                        rows[r][k] -= f * rows[c][k];
                    }
                }
            }
        }
    }
    // Multiplication by x on the basis (x², xy, xz, y², yz, z², x, y, z, 1):
    // x·x² … x·z² are the cubic monomials x³, x²y, x²z, xy², xyz, xz² (rows
    // 0..6 after elimination give them in the basis); x·x, x·y, x·z, x·1
    // are the basis elements x², xy, xz, x.
    let mut action = Mat::<f64>::zeros(10, 10);
    for k in 0..6 {
        for j in 0..10 {
            action[(k, j)] = -rows[k][10 + j];
        }
    }
    action[(6, 0)] = 1.0;
    action[(7, 1)] = 1.0;
    action[(8, 2)] = 1.0;
    action[(9, 6)] = 1.0;
    let Ok(eig) = action.eigen() else {
        return Vec::new();
    };
    let (values, vectors) = (eig.S().column_vector(), eig.U());
    let mut out = Vec::new();
    for k in 0..10 {
        let lambda = values[k];
        if lambda.im.abs() > 1e-8 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let one = vectors[(9, k)];
        let norm = one.re * one.re + one.im * one.im;
        if norm < 1e-24 {
            continue;
        }
        // v / v₉ (complex division), real part.
        let real = |i: usize| {
            let v = vectors[(i, k)];
            (v.re * one.re + v.im * one.im) / norm
        };
        let (x, y, z) = (real(6), real(7), real(8));
        let m: [f64; 9] = std::array::from_fn(|i| {
            x * basis[0][i] + y * basis[1][i] + z * basis[2][i] + basis[3][i]
        });
        let e = from_rows(&m);
        let n = (0..3)
            .map(|c| e.col(c).length_squared())
            .sum::<f64>()
            .sqrt();
        if n.is_finite() && n > 0.0 {
            out.push(e * (1.0 / n));
        }
    }
    out
}

/// Squared Sampson distance of `a ↔ b` to the epipolar geometry `e`
/// (normalised units).
pub fn sampson2(e: &DMat3, a: DVec2, b: DVec2) -> f64 {
    let (p, q) = (a.extend(1.0), b.extend(1.0));
    let ep = *e * p;
    let etq = e.transpose() * q;
    let num = q.dot(ep);
    let den = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
    if den <= 0.0 {
        return f64::INFINITY;
    }
    num * num / den
}

/// An essential matrix fitted by RANSAC, with its inliers.
#[derive(Clone, Debug)]
pub struct EssentialFit {
    /// The essential matrix (`bᵀ E a = 0`, unit Frobenius norm).
    pub e: DMat3,
    /// Which correspondences are inliers.
    pub inliers: Vec<bool>,
    /// How many.
    pub count: usize,
}

/// The essential matrix of `a ↔ b` by five-point RANSAC on the Sampson
/// distance, refitted on its inliers; `None` below 8 correspondences or
/// when no sample gave a model.
pub fn ransac_essential(a: &[DVec2], b: &[DVec2], r: &Ransac) -> Option<EssentialFit> {
    let n = a.len();
    if n < 8 {
        return None;
    }
    let t2 = r.threshold * r.threshold;
    let classify = |e: &DMat3| -> (Vec<bool>, usize) {
        let inl: Vec<bool> = (0..n).map(|i| sampson2(e, a[i], b[i]) <= t2).collect();
        let count = inl.iter().filter(|&&x| x).count();
        (inl, count)
    };
    let mut best: Option<EssentialFit> = None;
    let (mut draw, mut trials, mut done) = (0u64, r.max_iterations, 0);
    while done < trials {
        done += 1;
        let idx = sample::<5>(n, r.seed, &mut draw);
        let sa = idx.map(|i| a[i]);
        let sb = idx.map(|i| b[i]);
        for e in five_point(&sa, &sb) {
            let (inliers, count) = classify(&e);
            if best.as_ref().is_none_or(|f| count > f.count) {
                trials = ransac_trials(
                    count as f64 / n as f64,
                    5,
                    r.confidence,
                    50,
                    r.max_iterations,
                );
                best = Some(EssentialFit { e, inliers, count });
            }
        }
    }
    let mut best = best?;
    // Least squares on the inliers, kept when it explains at least as many.
    for _ in 0..2 {
        let (ia, ib): (Vec<DVec2>, Vec<DVec2>) = (0..n)
            .filter(|&i| best.inliers[i])
            .map(|i| (a[i], b[i]))
            .unzip();
        let Some(e) = eight_point(&ia, &ib) else {
            break;
        };
        let (inliers, count) = classify(&e);
        if count < best.count {
            break;
        }
        best = EssentialFit { e, inliers, count };
    }
    Some(best)
}

/// The point seen at `a` in the first view and `b` in the second, in
/// first-view coordinates (linear triangulation), with `(R, t)` the second
/// view's pose relative to the first.
pub fn triangulate_pair(r: &DMat3, t: DVec3, a: DVec2, b: DVec2) -> Option<DVec3> {
    triangulate(&[(View::IDENTITY, a), (View { r: *r, t }, b)])
}

/// The relative pose of an essential matrix that puts the most of the
/// `inliers` in front of both cameras, `|t| = 1`, with those points'
/// mask. `None` when no decomposition has any point in front.
pub fn relative_pose(
    e: &DMat3,
    a: &[DVec2],
    b: &[DVec2],
    inliers: &[bool],
) -> Option<(DMat3, DVec3, Vec<bool>)> {
    let (mut u, _, mut v) = svd3(*e)?;
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v.determinant() < 0.0 {
        v = -v;
    }
    let w = DMat3::from_cols(DVec3::Y, -DVec3::X, DVec3::Z);
    let t = u.col(2);
    let mut best: Option<(DMat3, DVec3, Vec<bool>, usize)> = None;
    for r in [u * w * v.transpose(), u * w.transpose() * v.transpose()] {
        for t in [t, -t] {
            let front: Vec<bool> = (0..a.len())
                .map(|i| {
                    inliers[i]
                        && triangulate_pair(&r, t, a[i], b[i])
                            .is_some_and(|x| x.z > 0.0 && (r * x + t).z > 0.0)
                })
                .collect();
            let count = front.iter().filter(|&&f| f).count();
            if best.as_ref().is_none_or(|b| count > b.3) {
                best = Some((r, t, front, count));
            }
        }
    }
    best.filter(|b| b.3 > 0).map(|(r, t, f, _)| (r, t, f))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded::splitmix64;

    fn scene(seed: u64) -> (DMat3, DVec3, Vec<DVec2>, Vec<DVec2>) {
        let u = |i: u64| (splitmix64(seed, i) as f64 / u64::MAX as f64) * 2.0 - 1.0;
        let r = DMat3::from_euler(glam::EulerRot::YXZ, 0.2 * u(1), 0.1 * u(2), 0.05 * u(3));
        let t = DVec3::new(u(4), 0.3 * u(5), 0.2 * u(6)).normalize();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for i in 0..40 {
            let x = DVec3::new(
                2.0 * u(10 + 3 * i),
                1.5 * u(11 + 3 * i),
                4.0 + 2.0 * u(12 + 3 * i),
            );
            let y = r * x + t;
            a.push(x.truncate() / x.z);
            b.push(y.truncate() / y.z);
        }
        (r, t, a, b)
    }

    #[test]
    fn five_point_recovers_the_true_essential_matrix() {
        for seed in 0..20 {
            let (r, t, a, b) = scene(seed);
            let skew = DMat3::from_cols(
                DVec3::new(0.0, t.z, -t.y),
                DVec3::new(-t.z, 0.0, t.x),
                DVec3::new(t.y, -t.x, 0.0),
            );
            let truth = skew * r;
            let truth = truth
                * (1.0
                    / (0..3)
                        .map(|c| truth.col(c).length_squared())
                        .sum::<f64>()
                        .sqrt());
            let sols = five_point(
                &[a[0], a[1], a[2], a[3], a[4]],
                &[b[0], b[1], b[2], b[3], b[4]],
            );
            assert!(
                !sols.is_empty() && sols.len() <= 10,
                "seed {seed}: {}",
                sols.len()
            );
            let best = sols
                .iter()
                .map(|e| {
                    let d = |s: f64| {
                        (0..3)
                            .map(|c| (e.col(c) - s * truth.col(c)).length_squared())
                            .sum::<f64>()
                    };
                    d(1.0).min(d(-1.0)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1e-8,
                "seed {seed}: closest solution {best:e} from the truth"
            );
            for e in &sols {
                for i in 0..5 {
                    assert!(sampson2(e, a[i], b[i]) < 1e-20);
                }
            }
        }
    }

    #[test]
    fn ransac_and_decomposition_find_the_pose_among_outliers() {
        let (r, t, a, mut b) = scene(7);
        for (i, q) in b.iter_mut().enumerate().take(12) {
            *q += DVec2::new(0.05 * (i as f64 - 6.0), 0.03);
        }
        let fit = ransac_essential(
            &a,
            &b,
            &Ransac {
                threshold: 1e-4,
                max_iterations: 500,
                confidence: 0.999,
                seed: 3,
            },
        )
        .unwrap();
        assert_eq!(
            fit.count,
            28 + fit.inliers[..12].iter().filter(|&&x| x).count()
        );
        assert!(fit.inliers[12..].iter().all(|&x| x));
        let (r2, t2, front) = relative_pose(&fit.e, &a, &b, &fit.inliers).unwrap();
        assert!(
            (r2 - r).to_cols_array().iter().all(|d| d.abs() < 1e-6),
            "{r2} vs {r}"
        );
        assert!((t2 - t).length() < 1e-6, "{t2} vs {t}");
        assert!(front[12..].iter().all(|&x| x));
    }
}
