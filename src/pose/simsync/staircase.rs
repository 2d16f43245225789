//! The fast certifiable solver: a Riemannian staircase that starts at rank 3.
//!
//! Rank 3 is the original problem (`X_i = s_i R_i`), solved to high accuracy by damped Newton
//! ([`super::newton`]) from the linear initialisation or a warm start, then checked with the dual
//! certificate. If `lambda_min(S) < -tol`, the factor is lifted to rank `r + 1` along the
//! eigenvector of `lambda_min(S)` at the best rank-3 point so far (at a rank-3 critical point,
//! a descent direction of the rank-4 problem), block-coordinate
//! descent ([`super::bcd`]) runs at that rank, the result is rounded to rank 3 and polished by
//! Newton, and certified again, up to `max_rank`.

use std::time::{Duration, Instant};

use faer::{Mat, Side};
use glam::DMat3;

use super::bcd::bcd;
use super::certificate::{certificate_matrix, certify, Certificate};
use super::linalg::stack;
use super::newton::{linear_initialisation, newton, NewtonOptions};
use super::problem::SyncProblem;
use super::rounding::round_gram;
use super::SimSyncError;

/// Settings of the staircase solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaircaseOptions {
    /// Newton stopping rules at rank 3.
    pub newton: NewtonOptions,
    /// Highest factor rank the staircase climbs to.
    pub max_rank: usize,
    /// Sweep limit of block-coordinate descent at each rank above 3.
    pub max_bcd_sweeps: usize,
    /// Relative decrease per sweep below which block-coordinate descent stops.
    pub bcd_tolerance: f64,
}

impl Default for StaircaseOptions {
    fn default() -> Self {
        Self {
            newton: NewtonOptions::default(),
            max_rank: 6,
            max_bcd_sweeps: 3000,
            bcd_tolerance: 1e-12,
        }
    }
}

/// Outcome of the staircase.
#[derive(Debug, Clone)]
pub(crate) struct StaircaseResult {
    pub x: Vec<DMat3>,
    pub certificate: Certificate,
    pub iterations: usize,
    pub escapes: usize,
    pub certificate_time: Duration,
}

/// Local solve only: Newton from `init` (or the linear initialisation).
pub(crate) fn local_solve(
    problem: &SyncProblem,
    init: Option<&[DMat3]>,
    options: &StaircaseOptions,
) -> Result<(Vec<DMat3>, usize), SimSyncError> {
    let x0 = match init {
        Some(x) if x.len() != problem.num_frames() => {
            return Err(SimSyncError::InvalidConfig(format!(
                "warm start has {} frames, the problem {}",
                x.len(),
                problem.num_frames()
            )))
        }
        Some(x) => x.to_vec(),
        None => linear_initialisation(problem)?,
    };
    let r = newton(problem, &x0, &options.newton)?;
    Ok((r.x, r.iterations))
}

/// Runs the staircase and certifies the result with `certificate_tolerance` (relative).
pub(crate) fn solve(
    problem: &SyncProblem,
    init: Option<&[DMat3]>,
    options: &StaircaseOptions,
    certificate_tolerance: f64,
) -> Result<StaircaseResult, SimSyncError> {
    let (x, mut iterations) = local_solve(problem, init, options)?;
    let mut certificate_time = Duration::ZERO;
    let start = Instant::now();
    let certificate = certify(problem, &x, certificate_tolerance)?;
    certificate_time += start.elapsed();
    let mut best = StaircaseResult {
        x,
        certificate,
        iterations,
        escapes: 0,
        certificate_time,
    };
    let n = problem.num_frames();
    // Each escape starts from the best rank-3 point found so far, lifted one
    // rank higher along the eigenvector of S's most negative eigenvalue (a
    // descent direction at that point), so every step of the staircase
    // climbs from a point whose certificate failed.
    for rank in 4..=options.max_rank {
        if best.certificate.certified {
            break;
        }
        let (s, _, _) = certificate_matrix(problem, &best.x);
        let eig = s
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| SimSyncError::LinearAlgebra(format!("eigenvectors of S: {e:?}")))?;
        let base = stack(&best.x);
        let alpha = 0.1 * (n as f64).sqrt();
        let mut y = Mat::from_fn(rank, 3 * n, |row, col| {
            if row < 3 {
                base[(row, col)]
            } else if row == rank - 1 {
                alpha * eig.U()[(col, 0)]
            } else {
                0.0
            }
        });
        iterations += bcd(
            problem,
            &mut y,
            options.max_bcd_sweeps,
            options.bcd_tolerance,
        );
        let rounded = round_gram((y.transpose() * &y).as_ref())?;
        let polished = newton(problem, &rounded.x, &options.newton)?;
        iterations += polished.iterations;
        let start = Instant::now();
        let certificate = certify(problem, &polished.x, certificate_tolerance)?;
        best.certificate_time += start.elapsed();
        best.escapes += 1;
        if certificate.certified || certificate.objective < best.certificate.objective {
            best.x = polished.x;
            best.certificate = certificate;
        }
    }
    best.iterations = iterations;
    Ok(best)
}
