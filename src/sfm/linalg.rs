//! The small dense linear algebra the solvers share: the smallest
//! eigenvector of a symmetric matrix (the null vector of a DLT's normal
//! equations), a sorted 3 × 3 SVD, and the real roots of a polynomial.

use faer::Mat;
use glam::{DMat3, DVec3};

/// The eigenvector of the smallest eigenvalue of a symmetric `N × N`
/// matrix (cyclic Jacobi; exact enough for the small normal equations of
/// the solvers here).
#[allow(clippy::needless_range_loop)] // index loops read as the rotations they apply
pub fn smallest_eigenvector<const N: usize>(m: &[[f64; N]; N]) -> Option<[f64; N]> {
    let mut a = *m;
    let mut v = [[0.0f64; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let scale: f64 = (0..N).map(|i| a[i][i].abs()).sum::<f64>().max(1e-300);
    for _ in 0..60 {
        let mut off = 0.0;
        for i in 0..N {
            for j in 0..N {
                if i != j {
                    off += a[i][j] * a[i][j];
                }
            }
        }
        if off <= 1e-30 * scale * scale {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = if theta == 0.0 {
                    1.0
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let k = (0..N).min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))?;
    let out: [f64; N] = std::array::from_fn(|i| v[i][k]);
    out.iter().all(|x| x.is_finite()).then_some(out)
}

/// The singular value decomposition `M = U diag(s) Vᵀ` of a 3 × 3 matrix,
/// singular values descending.
pub fn svd3(m: DMat3) -> Option<(DMat3, DVec3, DMat3)> {
    let a = Mat::<f64>::from_fn(3, 3, |i, j| m.col(j)[i]);
    let svd = a.svd().ok()?;
    let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let col = |x: faer::MatRef<'_, f64>, k: usize| DVec3::new(x[(0, k)], x[(1, k)], x[(2, k)]);
    Some((
        DMat3::from_cols(col(u, order[0]), col(u, order[1]), col(u, order[2])),
        DVec3::new(s[order[0]], s[order[1]], s[order[2]]),
        DMat3::from_cols(col(v, order[0]), col(v, order[1]), col(v, order[2])),
    ))
}

/// The real roots of `c[0] + c[1] x + … + c[n] xⁿ` (eigenvalues of the
/// companion matrix, each polished by Newton's method).
pub fn real_roots(c: &[f64]) -> Vec<f64> {
    let mut c = c.to_vec();
    while c.len() > 1 && c.last().is_some_and(|&x| x.abs() < 1e-14) {
        c.pop();
    }
    let n = c.len() - 1;
    if n == 0 {
        return Vec::new();
    }
    let lead = c[n];
    let mut m = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        m[(0, i)] = -c[n - 1 - i] / lead;
        if i + 1 < n {
            m[(i + 1, i)] = 1.0;
        }
    }
    let Ok(values) = m.eigenvalues() else {
        return Vec::new();
    };
    let eval = |x: f64| {
        c.iter()
            .rev()
            .fold((0.0, 0.0), |(p, d), &k| (p * x + k, d * x + p))
    };
    values
        .iter()
        .filter(|z| z.im.abs() <= 1e-6 * (1.0 + z.re.abs()))
        .map(|z| {
            let mut x = z.re;
            for _ in 0..3 {
                let (p, d) = eval(x);
                if d.abs() > 1e-300 {
                    x -= p / d;
                }
            }
            x
        })
        .filter(|x| x.is_finite())
        .collect()
}
