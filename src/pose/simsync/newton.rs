//! Damped Riemannian Newton on the rank-3 manifold `X_i = s_i R_i` (`X_1 = I` fixed).
//!
//! Each frame `i >= 2` has 4 coordinates `(a_i, w_i)` for the retraction
//! `X_i <- e^(a_i) X_i exp([w_i]x)`. The pullback of `f` has gradient and Hessian in closed form:
//! with `G = X C` and `M_i = X_i^T G_i`, the gradient is `(2 tr M_i, 2 <[e_k]x, M_i>)` and the
//! Hessian is `2 <B_l, (X_j^T X_i) B_k C_ij>` over the basis `B = (I, [e_1]x, [e_2]x, [e_3]x)`
//! plus the block-diagonal curvature term of the exponential map; the scale penalty adds its
//! own first and second derivatives in `a_i`. The `4(N-1)` system is solved by dense Cholesky
//! with Levenberg-Marquardt damping.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use glam::{DMat3, DVec3};

use super::linalg::{
    block, exp_so3, project_scaled_rotation, sigma, skew, skew_inner, stack, sym, trace,
};
use super::problem::SyncProblem;
use super::SimSyncError;

/// Stopping rules of the Newton iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonOptions {
    /// Maximum number of Newton iterations.
    pub max_iterations: usize,
    /// Stop when the largest step coordinate (radians / log-scale) is below this.
    pub step_tolerance: f64,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            step_tolerance: 1e-11,
        }
    }
}

/// Outcome of a Newton run.
#[derive(Debug, Clone)]
pub(crate) struct NewtonResult {
    pub x: Vec<DMat3>,
    pub iterations: usize,
}

/// Initial guess from the linear relaxation `min_X tr(X C X^T)` with `X_1 = I` and no other
/// constraint (`X_rest = -C_1r C_rr^-1`), each block projected to the nearest `s_i R_i`.
pub(crate) fn linear_initialisation(problem: &SyncProblem) -> Result<Vec<DMat3>, SimSyncError> {
    let n = problem.num_frames();
    if n == 1 {
        return Ok(vec![DMat3::IDENTITY]);
    }
    let c = problem.cost();
    let m = 3 * n;
    let crr = c.submatrix(3, 3, m - 3, m - 3).to_owned();
    let cr1 = c.submatrix(3, 0, m - 3, 3).to_owned();
    let llt = crr.llt(Side::Lower).map_err(|_| {
        SimSyncError::Degenerate("the cost matrix restricted to frames 2..N is singular".into())
    })?;
    let xr_t = -llt.solve(&cr1);
    let mut x = vec![DMat3::IDENTITY; n];
    for (i, xi) in x.iter_mut().enumerate().skip(1) {
        let (s, r) = project_scaled_rotation(block(xr_t.as_ref(), 3 * (i - 1), 0).transpose());
        *xi = r * s.max(1e-3);
    }
    Ok(x)
}

fn basis(k: usize) -> DMat3 {
    match k {
        0 => DMat3::IDENTITY,
        _ => skew(DVec3::AXES[k - 1]),
    }
}

fn basis_inner(l: usize, t: DMat3) -> f64 {
    match l {
        0 => trace(t),
        _ => skew_inner(t)[l - 1],
    }
}

/// Gradient and Hessian of the pullback at `x`.
fn derivatives(problem: &SyncProblem, x: &[DMat3]) -> (Vec<f64>, Mat<f64>) {
    let n = x.len();
    let dim = 4 * (n - 1);
    let lambda = problem.scale_regularisation();
    let g = stack(x) * problem.cost();
    let mut grad = vec![0.0; dim];
    let mut h = Mat::<f64>::zeros(dim, dim);
    let basis_c: Vec<DMat3> = (0..4).map(basis).collect();
    for i in 1..n {
        let vi = 4 * (i - 1);
        for j in i..n {
            let vj = 4 * (j - 1);
            let p = x[j].transpose() * x[i];
            let cij = problem.cost_block(i, j);
            for (k, bk) in basis_c.iter().enumerate() {
                let t = p * *bk * cij;
                for l in 0..4 {
                    let val = 2.0 * basis_inner(l, t);
                    h[(vi + k, vj + l)] = val;
                    h[(vj + l, vi + k)] = val;
                }
            }
        }
        let m = x[i].transpose() * block(g.as_ref(), 0, 3 * i);
        let sig = sigma(x[i]);
        let mv = skew_inner(m);
        grad[vi] = 2.0 * trace(m) + 4.0 * lambda * sig * (sig - 1.0);
        h[(vi, vi)] += 2.0 * trace(m) + 8.0 * lambda * sig * (2.0 * sig - 1.0);
        let curv = sym(m) - DMat3::IDENTITY * trace(m);
        for a in 0..3 {
            grad[vi + 1 + a] = 2.0 * mv[a];
            h[(vi, vi + 1 + a)] += 2.0 * mv[a];
            h[(vi + 1 + a, vi)] += 2.0 * mv[a];
            for b in 0..3 {
                h[(vi + 1 + a, vi + 1 + b)] += 2.0 * curv.col(b)[a];
            }
        }
    }
    (grad, h)
}

fn retract(x: &[DMat3], step: &[f64]) -> Vec<DMat3> {
    let mut out = x.to_vec();
    for (i, xi) in out.iter_mut().enumerate().skip(1) {
        let v = 4 * (i - 1);
        let w = DVec3::new(step[v + 1], step[v + 2], step[v + 3]);
        *xi = *xi * exp_so3(w) * step[v].exp();
    }
    out
}

/// Runs damped Newton from `x0` (blocks are first projected to `s_i R_i`, `X_1 = I`).
pub(crate) fn newton(
    problem: &SyncProblem,
    x0: &[DMat3],
    options: &NewtonOptions,
) -> Result<NewtonResult, SimSyncError> {
    let n = problem.num_frames();
    let mut x: Vec<DMat3> = x0
        .iter()
        .map(|&xi| {
            let (s, r) = project_scaled_rotation(xi);
            r * s.max(1e-3)
        })
        .collect();
    x[0] = DMat3::IDENTITY;
    if n == 1 {
        return Ok(NewtonResult { x, iterations: 0 });
    }
    let dim = 4 * (n - 1);
    let mut f = problem.objective(&x);
    let mut mu = 0.0_f64;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        let (grad, h) = derivatives(problem, &x);
        let diag_scale = (0..dim)
            .map(|k| h[(k, k)].abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        let rhs = Mat::from_fn(dim, 1, |k, _| -grad[k]);
        let mut converged = false;
        loop {
            let mut hd = h.clone();
            for k in 0..dim {
                hd[(k, k)] += mu * (h[(k, k)].abs() + 1e-9 * diag_scale);
            }
            let Ok(llt) = hd.llt(Side::Lower) else {
                mu = (mu * 10.0).max(1e-8);
                if mu > 1e12 {
                    return Err(SimSyncError::Degenerate("Newton damping diverged".into()));
                }
                continue;
            };
            let d = llt.solve(&rhs);
            let step: Vec<f64> = (0..dim).map(|k| d[(k, 0)]).collect();
            let step_norm = step.iter().fold(0.0_f64, |a, &b| a.max(b.abs()));
            let x_new = retract(&x, &step);
            if step_norm < options.step_tolerance {
                x = x_new;
                converged = true;
                break;
            }
            let f_new = problem.objective(&x_new);
            if f_new <= f {
                x = x_new;
                f = f_new;
                mu = if mu < 1e-10 { 0.0 } else { mu / 10.0 };
                break;
            }
            mu = (mu * 10.0).max(1e-8);
            if mu > 1e12 {
                converged = true;
                break;
            }
        }
        if converged {
            break;
        }
    }
    Ok(NewtonResult { x, iterations })
}
