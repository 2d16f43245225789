//! Exact block-coordinate descent on the rank-r Burer-Monteiro factor `Y` (r x 3N), `Y_i = s_i U_i`,
//! `U_i` in St(3, r): used by the staircase to move away from a non-certified rank-3 point.
//!
//! With the other blocks fixed, `f = s^2 tr(C_ii) + 2 s <U, B_i> + lambda (s^2 - 1)^2` where
//! `B_i = sum_{j != i} Y_j C_ji` (because `U^T U = I`), so `U = -polar(B_i)` and `s` is the
//! positive root of `4 lambda s^3 + (2 tr C_ii - 4 lambda) s - 2 ||B_i||_* = 0` (`s_1 = 1`).

use faer::Mat;

use super::problem::SyncProblem;

/// Positive root of `4 lambda s^3 + (2 c - 4 lambda) s - 2 nuc = 0` (the block-optimal scale).
fn block_scale(c: f64, nuc: f64, lambda: f64) -> f64 {
    if lambda == 0.0 {
        return if c > 0.0 { nuc / c } else { 0.0 };
    }
    let f = |s: f64| 4.0 * lambda * s * s * s + (2.0 * c - 4.0 * lambda) * s - 2.0 * nuc;
    let (mut lo, mut hi) = (0.0, 1.0);
    while f(hi) < 0.0 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// `tr(Y C Y^T) + lambda sum_{i>=2} (s_i^2 - 1)^2` from `Y` and `G = Y C`.
fn objective(y: &Mat<f64>, g: &Mat<f64>, lambda: f64) -> f64 {
    let r = y.nrows();
    let n = y.ncols() / 3;
    let mut f = 0.0;
    for row in 0..r {
        for col in 0..y.ncols() {
            f += y[(row, col)] * g[(row, col)];
        }
    }
    for i in 1..n {
        let mut sq = 0.0;
        for row in 0..r {
            for c in 0..3 {
                sq += y[(row, 3 * i + c)].powi(2);
            }
        }
        f += lambda * (sq / 3.0 - 1.0).powi(2);
    }
    f
}

/// Runs sweeps until the relative decrease of a sweep is below `tolerance` or `max_sweeps`.
/// Returns the number of sweeps.
pub(crate) fn bcd(
    problem: &SyncProblem,
    y: &mut Mat<f64>,
    max_sweeps: usize,
    tolerance: f64,
) -> usize {
    let r = y.nrows();
    let n = problem.num_frames();
    let lambda = problem.scale_regularisation();
    let c = problem.cost();
    let mut g = &*y * c;
    let mut f = objective(y, &g, lambda);
    let mut sweeps = 0;
    while sweeps < max_sweeps {
        sweeps += 1;
        for i in 0..n {
            let cii = c.submatrix(3 * i, 3 * i, 3, 3);
            let yi = y.as_ref().submatrix(0, 3 * i, r, 3).to_owned();
            let b = g.as_ref().submatrix(0, 3 * i, r, 3) - &yi * cii;
            let Ok(svd) = b.thin_svd() else { continue };
            let nuc: f64 = (0..3).map(|k| svd.S().column_vector()[k]).sum();
            if nuc <= 0.0 {
                continue;
            }
            let polar = svd.U() * svd.V().transpose();
            let trc = cii[(0, 0)] + cii[(1, 1)] + cii[(2, 2)];
            let s = if i == 0 {
                1.0
            } else {
                block_scale(trc, nuc, lambda)
            };
            let new = polar * (-s);
            let delta = &new - &yi;
            g += &delta * c.submatrix(3 * i, 0, 3, 3 * n);
            y.as_mut().submatrix_mut(0, 3 * i, r, 3).copy_from(&new);
        }
        let f_new = objective(y, &g, lambda);
        let decrease = f - f_new;
        f = f_new;
        if decrease <= tolerance * f.abs().max(f64::MIN_POSITIVE) {
            break;
        }
    }
    sweeps
}
