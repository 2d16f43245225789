//! Rounding a Gram matrix `Z ~ X^T X` (3N x 3N) to scaled rotations `X_i = s_i R_i` with `X_1 = I`.

use faer::{Mat, MatRef, Side};
use glam::DMat3;

use super::linalg::{block, project_scaled_rotation};
use super::SimSyncError;

/// Result of rounding: scaled rotations and the eigenvalues of `Z` beyond the third.
#[derive(Debug, Clone)]
pub struct Rounded {
    /// `X_i = s_i R_i` with `R_i` in SO(3) and `X_1 = I`.
    pub x: Vec<DMat3>,
    /// Fourth-largest eigenvalue of `Z` divided by the largest (0 when `Z` has rank 3).
    pub rank_ratio: f64,
}

/// Rounds `Z`: top-3 eigenpairs `Z ~ U L U^T`, `X = L^(1/2) U^T`, gauge `X <- X_1^-1 X`,
/// then each block is projected to the nearest `s_i R_i` (`R_i` in SO(3), `s_i = <R_i, X_i> / 3`).
pub fn round_gram(z: MatRef<'_, f64>) -> Result<Rounded, SimSyncError> {
    let m = z.nrows();
    if m == 0 || m % 3 != 0 || z.ncols() != m {
        return Err(SimSyncError::InvalidConfig(format!(
            "round_gram: Z must be square with a multiple of 3 rows, got {}x{}",
            m,
            z.ncols()
        )));
    }
    let n = m / 3;
    let eig = z
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| SimSyncError::LinearAlgebra(format!("eigendecomposition of Z: {e:?}")))?;
    let (u, s) = (eig.U(), eig.S().column_vector());
    let top = s[m - 1].max(f64::MIN_POSITIVE);
    let rank_ratio = if m > 3 { s[m - 4].max(0.0) / top } else { 0.0 };
    let mut xhat = Mat::<f64>::zeros(3, m);
    for r in 0..3 {
        let k = m - 1 - r;
        let scale = s[k].max(0.0).sqrt();
        for c in 0..m {
            xhat[(r, c)] = scale * u[(c, k)];
        }
    }
    let blocks: Vec<DMat3> = (0..n).map(|i| block(xhat.as_ref(), 0, 3 * i)).collect();
    if blocks[0].determinant().abs() < 1e-12 {
        return Err(SimSyncError::Degenerate(
            "first block of the rounded factor is singular".into(),
        ));
    }
    let gauge = blocks[0].inverse();
    let mut x: Vec<DMat3> = blocks
        .iter()
        .map(|&b| {
            let (s, r) = project_scaled_rotation(gauge * b);
            r * s
        })
        .collect();
    x[0] = DMat3::IDENTITY;
    Ok(Rounded { x, rank_ratio })
}
