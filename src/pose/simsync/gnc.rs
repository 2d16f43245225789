//! Graduated non-convexity with the truncated least squares loss (GNC-TLS, Yang et al. 2020)
//! over per-correspondence weights, run per edge, globally, or both ([`GncScope`]).
//!
//! Per edge, the model is the pairwise Sim(3) `p ~ s R q + t` fitted in closed form (weighted
//! Umeyama) and the residual is `||p - s R q - t|| / sqrt(s)`. Globally,
//! the residual of a correspondence is `r = ||X_i p + t_i - X_j q - t_j|| / sqrt(s_i s_j)`, normalised
//! by the two frame scales so that it is in the units of the lifted points (where depth noise
//! lives) and so that shrinking the scales (scale contraction) cannot make outliers look like
//! inliers. With the noise bound `cbar`, weights follow `w = 1` if `r^2 <= mu cbar^2 / (mu + 1)`,
//! `w = cbar sqrt(mu (mu + 1)) / r - mu` if `r^2 <= (mu + 1) cbar^2 / mu`, else `0`; `mu` starts
//! at `cbar^2 / (2 r_max^2 - cbar^2)` and grows by `mu_factor` per iteration until the weights
//! are binary; the final weights are `r^2 <= cbar^2`. If the rejection disconnects the view graph,
//! [`SimSyncError::Disconnected`] names the components.

use glam::{DMat3, DVec3};

use super::graph::{Correspondence, ViewGraph};
use super::linalg;
use super::problem::SyncProblem;
use super::SimSyncError;

/// Where GNC-TLS runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GncScope {
    /// On each edge's pairwise Sim(3), independently of the global solution (as the official
    /// pipeline does with TEASER++), then one weighted global solve. Cost: iterations times
    /// correspondences, no global re-solve.
    #[default]
    Edges,
    /// Around the global synchronisation, re-solving the weighted problem every iteration
    /// (warm-started); relies on the least-squares solution as its starting point. When that
    /// start is far off it can settle on wrong inliers (51° on the chain-like benchmark data,
    /// BENCHMARKS.md) while the certificate, which covers only the final weighted problem,
    /// still holds: prefer [`GncScope::Edges`] unless the outlier rate is low.
    Global,
    /// [`GncScope::Edges`], then [`GncScope::Global`] from the per-edge inliers' solution.
    EdgesThenGlobal,
}

/// Settings of the GNC-TLS loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GncOptions {
    /// Per edge, global, or both.
    pub scope: GncScope,
    /// Largest normalised residual (lifted-point units) of an inlier correspondence, `cbar`;
    /// with [`GncOptions::estimate_noise`], the most it may be.
    pub noise_bound: f64,
    /// Estimate the bound from the data (not in [`GncScope::Global`]): after a first per-edge pass
    /// with `noise_bound`, the bound becomes [`ESTIMATED_BOUND_PER_MEDIAN`] times the median
    /// residual of that pass's inliers, between a tenth of `noise_bound` and `noise_bound`,
    /// and the edges are run again with it. A fixed bound must be loose enough for the
    /// noisiest input it may meet; on cleaner data it lets through residuals many times the
    /// actual noise, which then pull the poses.
    pub estimate_noise: bool,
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
            scope: GncScope::Edges,
            noise_bound,
            estimate_noise: false,
            mu_factor: 1.4,
            max_iterations: 100,
            binary_tolerance: 1e-6,
        }
    }
}

/// What the GNC loop did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GncReport {
    /// GNC iterations: the most over edges plus the global ones.
    pub iterations: usize,
    /// Correspondences kept as inliers.
    pub inliers: usize,
    /// All correspondences.
    pub correspondences: usize,
    /// The noise bound used: the configured one, or the estimate.
    pub noise_bound: f64,
    /// Whether `noise_bound` is the estimate ([`GncOptions::estimate_noise`], and the tighter
    /// bound kept the view graph connected).
    pub estimated: bool,
}

/// The estimated bound over the median inlier residual: 3. For isotropic 3D Gaussian noise
/// (residual norms chi-distributed with 3 degrees of freedom, median 1.54 σ) that is 4.6 σ;
/// for noise along the viewing ray only (depth error, median 0.67 σ) 2.0 σ, which keeps 96 %
/// of the inliers. Between the two lies what lifting with a depth sensor produces.
pub const ESTIMATED_BOUND_PER_MEDIAN: f64 = 3.0;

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

/// Closed-form weighted Sim(3) `p ~ s R q + t` (Umeyama); `None` without weight or spread.
fn align(corr: &[Correspondence], w: &[f64]) -> Option<(f64, DMat3, DVec3)> {
    let (mut total, mut p, mut q) = (0.0, DVec3::ZERO, DVec3::ZERO);
    for (c, &wk) in corr.iter().zip(w) {
        let ww = c.weight * wk;
        total += ww;
        p += c.p * ww;
        q += c.q * ww;
    }
    if total <= 0.0 {
        return None;
    }
    let (p, q) = (p / total, q / total);
    let (mut cov, mut var) = (DMat3::ZERO, 0.0);
    for (c, &wk) in corr.iter().zip(w) {
        let ww = c.weight * wk / total;
        let (dp, dq) = (c.p - p, c.q - q);
        cov += DMat3::from_cols(dp * dq.x, dp * dq.y, dp * dq.z) * ww;
        var += ww * dq.length_squared();
    }
    if var <= 0.0 {
        return None;
    }
    let (s3, r) = linalg::project_scaled_rotation(cov);
    let s = 3.0 * s3 / var;
    if s <= 0.0 {
        return None;
    }
    Some((s, r, p - r * q * s))
}

/// Normalised squared residuals of an edge under the pairwise model.
fn edge_residuals(corr: &[Correspondence], (s, r, t): (f64, DMat3, DVec3)) -> Vec<f64> {
    corr.iter()
        .map(|c| (c.p - r * c.q * s - t).length_squared() / s)
        .collect()
}

/// Runs the GNC-TLS schedule: `update(weights) -> squared residuals` re-fits the model for the
/// given weights. Returns the final binary weights and the number of iterations.
fn schedule(
    options: &GncOptions,
    mut r2: Vec<Vec<f64>>,
    mut update: impl FnMut(&[Vec<f64>]) -> Result<Vec<Vec<f64>>, SimSyncError>,
) -> Result<(Vec<Vec<f64>>, usize), SimSyncError> {
    let cbar2 = options.noise_bound * options.noise_bound;
    let mut weights: Vec<Vec<f64>> = r2.iter().map(|r| vec![1.0; r.len()]).collect();
    let r2max = r2.iter().flatten().fold(0.0_f64, |a, &b| a.max(b));
    let mut iterations = 0;
    if r2max > cbar2 {
        let mut mu = cbar2 / (2.0 * r2max - cbar2);
        while iterations < options.max_iterations {
            iterations += 1;
            let mut non_binary = 0.0;
            for (we, re) in weights.iter_mut().zip(&r2) {
                for (w, &r) in we.iter_mut().zip(re) {
                    *w = tls_weight(r, cbar2, mu);
                    non_binary += *w * (1.0 - *w);
                }
            }
            r2 = update(&weights)?;
            if non_binary < options.binary_tolerance {
                break;
            }
            mu *= options.mu_factor;
        }
    }
    for (we, re) in weights.iter_mut().zip(&r2) {
        for (w, &r) in we.iter_mut().zip(re) {
            *w = if r <= cbar2 { 1.0 } else { 0.0 };
        }
    }
    Ok((weights, iterations))
}

/// The bound [`GncOptions::estimate_noise`] picks from per-edge weights: the median residual
/// of the inliers under each edge's refitted model, scaled and clamped (`cbar` if no edge kept
/// any inliers).
fn estimated_bound(graph: &ViewGraph, weights: &[Vec<f64>], cbar: f64) -> f64 {
    let mut residuals = Vec::new();
    for (e, w) in graph.edges.iter().zip(weights) {
        if let Some(model) = align(&e.correspondences, w) {
            let r2 = edge_residuals(&e.correspondences, model);
            residuals.extend(
                r2.iter()
                    .zip(w)
                    .filter(|(_, &wk)| wk > 0.0)
                    .map(|(r, _)| r.sqrt()),
            );
        }
    }
    if residuals.is_empty() {
        return cbar;
    }
    let mid = residuals.len() / 2;
    let median = *residuals.select_nth_unstable_by(mid, f64::total_cmp).1;
    (ESTIMATED_BOUND_PER_MEDIAN * median).clamp(0.1 * cbar, cbar)
}

/// Per-edge GNC-TLS: binary weights of one edge (all zero if fewer than 3 inliers remain).
fn edge_gnc(corr: &[Correspondence], options: &GncOptions) -> (Vec<f64>, usize) {
    let ones = vec![1.0; corr.len()];
    let Some(model) = align(corr, &ones) else {
        return (vec![0.0; corr.len()], 0);
    };
    let mut degenerate = false;
    let result = schedule(options, vec![edge_residuals(corr, model)], |w| {
        Ok(vec![match align(corr, &w[0]) {
            Some(m) => edge_residuals(corr, m),
            None => {
                degenerate = true;
                vec![f64::INFINITY; corr.len()]
            }
        }])
    });
    let (mut weights, iterations) = match result {
        Ok((mut w, it)) => (w.remove(0), it),
        Err(_) => (vec![0.0; corr.len()], 0),
    };
    if degenerate || weights.iter().filter(|&&w| w > 0.0).count() < 3 {
        weights.iter_mut().for_each(|w| *w = 0.0);
    }
    (weights, iterations)
}

/// Runs GNC-TLS in the configured scope with `local` as the weighted global solver
/// (warm-started from the previous iterate in the global scope).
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
    let mut iterations = 0;
    let mut weights: Vec<Vec<f64>> = graph
        .edges
        .iter()
        .map(|e| vec![1.0; e.correspondences.len()])
        .collect();
    let mut options = *options;
    let mut estimated = false;
    if options.scope != GncScope::Global {
        let per_edge = |options: &GncOptions, iterations: &mut usize| -> Vec<Vec<f64>> {
            graph
                .edges
                .iter()
                .map(|e| {
                    let (w, it) = edge_gnc(&e.correspondences, options);
                    *iterations = (*iterations).max(it);
                    w
                })
                .collect()
        };
        weights = per_edge(&options, &mut iterations);
        if options.estimate_noise {
            let tighter = GncOptions {
                noise_bound: estimated_bound(graph, &weights, options.noise_bound),
                ..options
            };
            let w = per_edge(&tighter, &mut iterations);
            // The tighter bound can leave an edge with under 3 inliers; if that cuts the view
            // graph, the first pass (which kept it whole) stands.
            if graph.ensure_connected(Some(&w)).is_ok() {
                weights = w;
                options = tighter;
                estimated = true;
            }
        }
        graph.ensure_connected(Some(&weights))?;
    }
    let options = &options;
    let mut problem = SyncProblem::with_multipliers(graph, scale_regularisation, Some(&weights))?;
    let mut x = local(&problem, None)?;
    if options.scope != GncScope::Edges {
        let r2 = squared_residuals(graph, &problem, &x);
        let (w, it) = schedule(options, r2, |w| {
            let p = SyncProblem::with_multipliers(graph, scale_regularisation, Some(w))?;
            x = local(&p, Some(&x))?;
            Ok(squared_residuals(graph, &p, &x))
        })?;
        weights = w;
        iterations += it;
        graph.ensure_connected(Some(&weights))?;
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
            noise_bound: options.noise_bound,
            estimated,
        },
    })
}
