//! Graduated non-convexity with the truncated least squares loss (GNC-TLS, Yang et al. 2020)
//! over per-correspondence weights.
//!
//! Residual of a correspondence: `r = ||X_i p + t_i - X_j q - t_j|| / sqrt(s_i s_j)`, normalised
//! by the two frame scales so that it is in the units of the lifted points (where depth noise
//! lives) and so that shrinking the scales (scale contraction) cannot make outliers look like
//! inliers. With the noise bound `cbar`, weights follow `w = 1` if `r^2 <= mu cbar^2 / (mu + 1)`,
//! `w = cbar sqrt(mu (mu + 1)) / r - mu` if `r^2 <= (mu + 1) cbar^2 / mu`, else `0`; `mu` starts
//! at `cbar^2 / (2 r_max^2 - cbar^2)` and grows by `mu_factor` per iteration until the weights
//! are binary. The last problem is re-solved with the binary weights.

use glam::DMat3;

use super::graph::ViewGraph;
use super::linalg;
use super::problem::SyncProblem;
use super::SimSyncError;

/// Settings of the GNC-TLS loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GncOptions {
    /// Largest normalised residual (lifted-point units) of an inlier correspondence, `cbar`.
    pub noise_bound: f64,
    /// Growth factor of `mu` per iteration.
    pub mu_factor: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Stop when `sum w (1 - w)` over correspondences is below this.
    pub binary_tolerance: f64,
}

impl GncOptions {
    /// Default schedule for a given noise bound.
    pub fn new(noise_bound: f64) -> Self {
        Self {
            noise_bound,
            mu_factor: 1.4,
            max_iterations: 100,
            binary_tolerance: 1e-6,
        }
    }
}

/// What the GNC loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GncReport {
    /// Number of GNC iterations (weighted solves after the first).
    pub iterations: usize,
    /// Correspondences kept as inliers.
    pub inliers: usize,
    /// All correspondences.
    pub correspondences: usize,
}

/// Final state of the GNC loop.
pub(crate) struct GncOutcome {
    /// Binary weight of each correspondence (edge, index).
    pub weights: Vec<Vec<f64>>,
    /// The problem built with those weights.
    pub problem: SyncProblem,
    /// Its local solution.
    pub x: Vec<DMat3>,
    /// Summary.
    pub report: GncReport,
}

/// Squared normalised residual of every correspondence at `x`.
pub(crate) fn squared_residuals(
    graph: &ViewGraph,
    problem: &SyncProblem,
    x: &[DMat3],
) -> Vec<Vec<f64>> {
    let t = problem.translations(x);
    let sigma: Vec<f64> = x.iter().map(|&xi| linalg::sigma(xi)).collect();
    graph
        .edges
        .iter()
        .map(|e| {
            let norm = (sigma[e.i] * sigma[e.j]).sqrt().max(f64::MIN_POSITIVE);
            e.correspondences
                .iter()
                .map(|c| (x[e.i] * c.p + t[e.i] - x[e.j] * c.q - t[e.j]).length_squared() / norm)
                .collect()
        })
        .collect()
}

fn tls_weight(r2: f64, cbar2: f64, mu: f64) -> f64 {
    if r2 <= mu / (mu + 1.0) * cbar2 {
        1.0
    } else if r2 <= (mu + 1.0) / mu * cbar2 {
        (cbar2 * mu * (mu + 1.0) / r2).sqrt() - mu
    } else {
        0.0
    }
}

/// Runs GNC-TLS with `local` as the inner weighted solver (warm-started from the previous
/// iterate).
pub(crate) fn gnc(
    graph: &ViewGraph,
    scale_regularisation: f64,
    options: &GncOptions,
    mut local: impl FnMut(&SyncProblem, Option<&[DMat3]>) -> Result<Vec<DMat3>, SimSyncError>,
) -> Result<GncOutcome, SimSyncError> {
    if !(options.noise_bound > 0.0 && options.mu_factor > 1.0) {
        return Err(SimSyncError::InvalidConfig(
            "GNC needs noise_bound > 0 and mu_factor > 1".into(),
        ));
    }
    let cbar2 = options.noise_bound * options.noise_bound;
    let mut weights: Vec<Vec<f64>> = graph
        .edges
        .iter()
        .map(|e| vec![1.0; e.correspondences.len()])
        .collect();
    let mut problem = SyncProblem::with_multipliers(graph, scale_regularisation, Some(&weights))?;
    let mut x = local(&problem, None)?;
    let mut r2 = squared_residuals(graph, &problem, &x);
    let r2max = r2.iter().flatten().fold(0.0_f64, |a, &b| a.max(b));
    let mut iterations = 0;
    if r2max > cbar2 {
        let mut mu = cbar2 / (2.0 * r2max - cbar2).max(cbar2 * 1e-12);
        while iterations < options.max_iterations {
            iterations += 1;
            let mut non_binary = 0.0;
            for (we, re) in weights.iter_mut().zip(&r2) {
                for (w, &r) in we.iter_mut().zip(re) {
                    *w = tls_weight(r, cbar2, mu);
                    non_binary += *w * (1.0 - *w);
                }
            }
            problem = SyncProblem::with_multipliers(graph, scale_regularisation, Some(&weights))?;
            x = local(&problem, Some(&x))?;
            r2 = squared_residuals(graph, &problem, &x);
            if non_binary < options.binary_tolerance {
                break;
            }
            mu *= options.mu_factor;
        }
        for (we, re) in weights.iter_mut().zip(&r2) {
            for (w, &r) in we.iter_mut().zip(re) {
                *w = if r <= cbar2 { 1.0 } else { 0.0 };
            }
        }
        problem = SyncProblem::with_multipliers(graph, scale_regularisation, Some(&weights))?;
        x = local(&problem, Some(&x))?;
    }
    let correspondences = weights.iter().map(Vec::len).sum();
    let inliers = weights.iter().flatten().filter(|&&w| w > 0.0).count();
    Ok(GncOutcome {
        weights,
        problem,
        x,
        report: GncReport {
            iterations,
            inliers,
            correspondences,
        },
    })
}
