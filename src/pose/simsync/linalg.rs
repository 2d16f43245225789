//! Small dense helpers shared by the SIM-Sync modules: 3x3 blocks of faer matrices, SO(3) maps.

use faer::{Mat, MatRef};
use glam::{DMat3, DQuat, DVec3};

/// Reads the 3x3 block whose top-left entry is `(r0, c0)`.
pub(crate) fn block(m: MatRef<'_, f64>, r0: usize, c0: usize) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(m[(r0, c0)], m[(r0 + 1, c0)], m[(r0 + 2, c0)]),
        DVec3::new(m[(r0, c0 + 1)], m[(r0 + 1, c0 + 1)], m[(r0 + 2, c0 + 1)]),
        DVec3::new(m[(r0, c0 + 2)], m[(r0 + 1, c0 + 2)], m[(r0 + 2, c0 + 2)]),
    )
}

/// Adds `b` into the 3x3 block of `m` whose top-left entry is `(r0, c0)`.
pub(crate) fn add_block(m: &mut Mat<f64>, r0: usize, c0: usize, b: DMat3) {
    for c in 0..3 {
        let col = b.col(c);
        for r in 0..3 {
            m[(r0 + r, c0 + c)] += col[r];
        }
    }
}

/// Stacks the blocks side by side into the 3 x 3N matrix `X = [X_1 .. X_N]`.
pub(crate) fn stack(x: &[DMat3]) -> Mat<f64> {
    Mat::from_fn(3, 3 * x.len(), |r, c| x[c / 3].col(c % 3)[r])
}

/// Frobenius inner product `<a, b> = tr(a^T b)`.
pub(crate) fn inner(a: DMat3, b: DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

/// Trace of a 3x3 matrix.
pub(crate) fn trace(a: DMat3) -> f64 {
    a.x_axis.x + a.y_axis.y + a.z_axis.z
}

/// Symmetric part `(a + a^T) / 2`.
pub(crate) fn sym(a: DMat3) -> DMat3 {
    (a + a.transpose()) * 0.5
}

/// The skew-symmetric matrix `[v]x` with `[v]x w = v x w`.
pub(crate) fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// `<[e_k]x, a>` for k = 0, 1, 2: the coordinates of `a - a^T` in the basis of `so(3)`.
pub(crate) fn skew_inner(a: DMat3) -> DVec3 {
    // Element (row r, column c) is a.col(c)[r].
    DVec3::new(
        a.y_axis.z - a.z_axis.y,
        a.z_axis.x - a.x_axis.z,
        a.x_axis.y - a.y_axis.x,
    )
}

/// Rotation `exp([w]x)`.
pub(crate) fn exp_so3(w: DVec3) -> DMat3 {
    DMat3::from_quat(DQuat::from_scaled_axis(w))
}

/// Nearest scaled rotation `s R` (Frobenius) to `m`: `R = U diag(1, 1, det(U V^T)) V^T`, `s = <R, m> / 3`.
pub(crate) fn project_scaled_rotation(m: DMat3) -> (f64, DMat3) {
    let a = Mat::from_fn(3, 3, |r, c| m.col(c)[r]);
    let svd = match a.svd() {
        Ok(svd) => svd,
        Err(_) => return (0.0, DMat3::IDENTITY),
    };
    let u = svd.U();
    let v = svd.V();
    let to_glam = |x: MatRef<'_, f64>| block(x, 0, 0);
    let (u, v) = (to_glam(u), to_glam(v));
    let d = (u * v.transpose()).determinant().signum();
    let r = u
        * DMat3::from_diagonal(DVec3::new(1.0, 1.0, if d == 0.0 { 1.0 } else { d }))
        * v.transpose();
    (inner(r, m) / 3.0, r)
}

/// Squared Frobenius norm of `X_i` divided by 3: the squared scale `sigma_i` of a scaled rotation.
pub(crate) fn sigma(x: DMat3) -> f64 {
    inner(x, x) / 3.0
}
