//! Reference solver: the Shor SDP solved by clarabel's interior-point method with a PSD cone.
//!
//! Variables are the upper triangle of `Z` (3N x 3N) stacked column-wise (index of `(r, c)`,
//! `r <= c`: `c (c + 1) / 2 + r`). The `5N + 1` equalities are `Z_11 = I` and, for `i >= 2`,
//! `[Z_ii]_11 = [Z_ii]_22 = [Z_ii]_33` with zero off-diagonals; the PSD cone row block is
//! `s = svec(Z)` (off-diagonals scaled by `sqrt 2`). The scale penalty `lambda (sigma_i - 1)^2`
//! enters through the quadratic objective. Each PSD cone adds a dense block of size
//! `n (n + 1) / 2` to clarabel's KKT system, so this is an oracle for small `N`, not the default.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use faer::Mat;

use super::problem::SyncProblem;
use super::SimSyncError;

/// Settings of the clarabel reference solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClarabelOptions {
    /// Refuse problems with more frames than this (memory grows like `N^4`).
    pub max_frames: usize,
    /// Gap and feasibility tolerances passed to clarabel.
    pub tolerance: f64,
    /// Iteration limit.
    pub max_iterations: u32,
    /// clarabel's KKT factorisation: `"qdldl"`, or `"faer"` when built with the `clarabel-faer`
    /// feature (the default then, and much faster on the dense PSD block).
    pub direct_solve_method: &'static str,
}

impl Default for ClarabelOptions {
    fn default() -> Self {
        Self {
            max_frames: 40,
            tolerance: 1e-10,
            max_iterations: 200,
            direct_solve_method: if cfg!(feature = "clarabel-faer") {
                "faer"
            } else {
                "qdldl"
            },
        }
    }
}

/// Optimal Gram matrix `Z`, the SDP objective and clarabel's iteration count.
#[derive(Debug, Clone)]
pub(crate) struct SdpSolution {
    pub z: Mat<f64>,
    pub objective: f64,
    pub iterations: usize,
}

fn index(r: usize, c: usize) -> usize {
    c * (c + 1) / 2 + r
}

/// Solves the SDP relaxation with clarabel.
pub(crate) fn solve_sdp(
    problem: &SyncProblem,
    options: &ClarabelOptions,
) -> Result<SdpSolution, SimSyncError> {
    let frames = problem.num_frames();
    if frames > options.max_frames {
        return Err(SimSyncError::ReferenceTooLarge {
            frames,
            limit: options.max_frames,
        });
    }
    let n = 3 * frames;
    let nv = n * (n + 1) / 2;
    let c = problem.cost();
    let lambda = problem.scale_regularisation();
    let mut q = vec![0.0; nv];
    for col in 0..n {
        for r in 0..=col {
            q[index(r, col)] = if r == col {
                c[(r, r)]
            } else {
                2.0 * c[(r, col)]
            };
        }
    }
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    for i in 1..frames {
        let k = index(3 * i, 3 * i);
        pi.push(k);
        pj.push(k);
        pv.push(2.0 * lambda);
        q[k] -= 2.0 * lambda;
    }
    let p = CscMatrix::new_from_triplets(nv, nv, pi, pj, pv);
    let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::new();
    let mut row = 0;
    let mut eq = |terms: &[(usize, f64)],
                  rhs: f64,
                  ai: &mut Vec<usize>,
                  aj: &mut Vec<usize>,
                  av: &mut Vec<f64>| {
        for &(k, v) in terms {
            ai.push(row);
            aj.push(k);
            av.push(v);
        }
        b.push(rhs);
        row += 1;
    };
    for d in 0..3 {
        eq(&[(index(d, d), 1.0)], 1.0, &mut ai, &mut aj, &mut av);
    }
    for (r, col) in [(0, 1), (0, 2), (1, 2)] {
        eq(&[(index(r, col), 1.0)], 0.0, &mut ai, &mut aj, &mut av);
    }
    for i in 1..frames {
        let o = 3 * i;
        eq(
            &[(index(o, o), 1.0), (index(o + 1, o + 1), -1.0)],
            0.0,
            &mut ai,
            &mut aj,
            &mut av,
        );
        eq(
            &[(index(o, o), 1.0), (index(o + 2, o + 2), -1.0)],
            0.0,
            &mut ai,
            &mut aj,
            &mut av,
        );
        for (r, col) in [(o, o + 1), (o, o + 2), (o + 1, o + 2)] {
            eq(&[(index(r, col), 1.0)], 0.0, &mut ai, &mut aj, &mut av);
        }
    }
    let m_eq = row;
    for col in 0..n {
        for r in 0..=col {
            let k = index(r, col);
            ai.push(m_eq + k);
            aj.push(k);
            av.push(if r == col {
                -1.0
            } else {
                -std::f64::consts::SQRT_2
            });
        }
    }
    b.extend(std::iter::repeat_n(0.0, nv));
    let a = CscMatrix::new_from_triplets(m_eq + nv, nv, ai, aj, av);
    let cones = [
        SupportedConeT::ZeroConeT(m_eq),
        SupportedConeT::PSDTriangleConeT(n),
    ];
    let settings = DefaultSettings {
        verbose: false,
        max_iter: options.max_iterations,
        tol_gap_abs: options.tolerance,
        tol_gap_rel: options.tolerance,
        tol_feas: options.tolerance,
        direct_solve_method: options.direct_solve_method.to_string(),
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| SimSyncError::Reference(format!("setup: {e}")))?;
    solver.solve();
    let sol = &solver.solution;
    if !matches!(
        sol.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return Err(SimSyncError::Reference(format!("status {:?}", sol.status)));
    }
    let z = Mat::from_fn(n, n, |r, col| sol.x[index(r.min(col), r.max(col))]);
    Ok(SdpSolution {
        z,
        objective: sol.obj_val + lambda * (frames - 1) as f64,
        iterations: sol.iterations as usize,
    })
}
