//! Dual certificate of global optimality for a rounded solution.
//!
//! With `D = blkdiag(diag(2 lambda (sigma_i - 1), 0, 0))` (the gradient of the scale penalty),
//! `G = (C + D) X^T`, `Lambda_i = sym(G_i X_i) / s_i^2` (made traceless for `i >= 2`, the
//! multiplier space of the constraints `Z_ii = sigma_i I`), the certificate matrix is
//! `S = C + D - blkdiag(Lambda_1 .. Lambda_N)`. If `S` is PSD the dual bound
//! `d = tr(Lambda_1) + lambda * sum_{i>=2} (1 - sigma_i^2)` is a lower bound on the SDP (hence
//! on the original problem), and the rounded solution is globally optimal up to `f(X) - d`.

use faer::{Mat, Side};
use glam::DMat3;

use super::linalg::{add_block, block, sigma, stack, sym, trace};
use super::problem::SyncProblem;
use super::SimSyncError;

/// Outcome of checking the dual certificate at a rounded solution.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// Smallest eigenvalue of the certificate matrix `S`.
    pub lambda_min: f64,
    /// Absolute tolerance used: `relative_tolerance * max(1, ||C||_F)`.
    pub tolerance: f64,
    /// Relative tolerance the absolute one was derived from.
    pub relative_tolerance: f64,
    /// `lambda_min >= -tolerance` and the optimum is unique (`unique`).
    pub certified: bool,
    /// The fourth-smallest eigenvalue of `S` exceeds the tolerance: the three
    /// zero eigenvalues every solution forces are the only ones, so the
    /// optimum (and the poses) are determined by the data.
    pub unique: bool,
    /// Objective of the rounded solution (an upper bound on the optimum).
    pub objective: f64,
    /// Dual value `d` of the multipliers.
    pub dual_value: f64,
    /// Lower bound on the optimum: `max(0, d + min(lambda_min, 0) * tr(Z))`, `tr(Z) = 3 sum sigma_i`
    /// of the rounded solution. Rigorous when `lambda_min >= 0` (it is then `d`); when
    /// `lambda_min < 0` it uses the rounded `tr(Z)` in place of the unknown optimal one and is an
    /// estimate, never below the trivial bound 0 (C is PSD).
    pub lower_bound: f64,
    /// `objective - lower_bound`.
    pub gap: f64,
    /// `|objective - lower_bound| / (1 + |objective| + |lower_bound|)`.
    pub relative_gap: f64,
}

/// The certificate matrix `S`, the dual value `d` and `tr(Z)` at `x`.
pub(crate) fn certificate_matrix(problem: &SyncProblem, x: &[DMat3]) -> (Mat<f64>, f64, f64) {
    let lambda = problem.scale_regularisation();
    let mut s = problem.cost().to_owned();
    for (i, &xi) in x.iter().enumerate().skip(1) {
        s[(3 * i, 3 * i)] += 2.0 * lambda * (sigma(xi) - 1.0);
    }
    let g = &s * stack(x).transpose();
    let mut dual = 0.0;
    for (i, &xi) in x.iter().enumerate() {
        let gi = block(g.as_ref(), 3 * i, 0);
        let si = sigma(xi).max(f64::MIN_POSITIVE);
        let mut li = sym(gi * xi) / si;
        if i == 0 {
            dual += trace(li);
        } else {
            li -= DMat3::IDENTITY * (trace(li) / 3.0);
        }
        add_block(&mut s, 3 * i, 3 * i, -li);
    }
    dual += lambda
        * x.iter()
            .skip(1)
            .map(|&xi| 1.0 - sigma(xi).powi(2))
            .sum::<f64>();
    let trace_z = 3.0 * x.iter().map(|&xi| sigma(xi)).sum::<f64>();
    (s, dual, trace_z)
}

/// Checks the certificate at `x` with `relative_tolerance` (scaled by `max(1, ||C||_F)`).
pub fn certify(
    problem: &SyncProblem,
    x: &[DMat3],
    relative_tolerance: f64,
) -> Result<Certificate, SimSyncError> {
    if x.len() != problem.num_frames() {
        return Err(SimSyncError::InvalidConfig(format!(
            "certify: {} poses for {} frames",
            x.len(),
            problem.num_frames()
        )));
    }
    if !(relative_tolerance.is_finite() && relative_tolerance >= 0.0) {
        return Err(SimSyncError::InvalidConfig(format!(
            "certificate tolerance {relative_tolerance} must be finite and >= 0"
        )));
    }
    let (s, dual_value, trace_z) = certificate_matrix(problem, x);
    let eig = s
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|e| SimSyncError::LinearAlgebra(format!("eigenvalues of S: {e:?}")))?;
    let lambda_min = eig[0];
    let tolerance = relative_tolerance * problem.cost().norm_l2().max(1.0);
    // S Xᵀ = 0 forces three zero eigenvalues; a fourth means other optima
    // exist (too few or degenerate correspondences), so the poses are not
    // determined by the data and must not be reported as certified.
    let unique = eig.len() <= 3 || eig[3] > tolerance;
    let objective = problem.objective(x);
    // C is PSD, so 0 bounds the optimum from below whatever the multipliers.
    let lower_bound = (dual_value + lambda_min.min(0.0) * trace_z).max(0.0);
    let gap = objective - lower_bound;
    Ok(Certificate {
        lambda_min,
        tolerance,
        relative_tolerance,
        certified: lambda_min >= -tolerance && unique,
        unique,
        objective,
        dual_value,
        lower_bound,
        gap,
        relative_gap: gap.abs() / (1.0 + objective.abs() + lower_bound.abs()),
    })
}
