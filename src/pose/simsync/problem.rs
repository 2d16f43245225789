//! The SIM-Sync cost after eliminating translations: `f(X) = tr(X C X^T) + lambda * sum_{i>=2} (s_i^2 - 1)^2`.
//!
//! With `X = [X_1 .. X_N]` (`X_i = s_i R_i`, gauge `X_1 = I`, `t_1 = 0`) and the residual
//! `X_i p + t_i - X_j q - t_j` of each correspondence, the weighted squared residuals sum to
//! `tr(X Q2 X^T) + 2 tr(X V T^T) + tr(T Q1 T^T)`. Minimising over `t_2 .. t_N` gives
//! `[t_2 .. t_N] = X A^T` with `A = -Q1bar^-1 Vbar^T` (the translation map) and
//! `C = Q2 - Vbar Q1bar^-1 Vbar^T`, where `Q1bar`, `Vbar` drop the first frame.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Side};
use glam::{DMat3, DVec3};

use super::graph::ViewGraph;
use super::linalg::{add_block, block, sigma, stack};
use super::SimSyncError;

/// Weighted first and second moments of one edge's correspondences.
#[derive(Debug, Clone, Copy)]
struct EdgeSums {
    w: f64,
    p: DVec3,
    q: DVec3,
    pp: DMat3,
    qq: DMat3,
    pq: DMat3,
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// A connected SIM-Sync problem with its dense cost matrix `C` (3N x 3N) and translation map.
#[derive(Debug, Clone)]
pub struct SyncProblem {
    c: Mat<f64>,
    translation_map: Mat<f64>,
    scale_regularisation: f64,
}

impl SyncProblem {
    /// Builds the problem of a connected view graph with correspondence weights as given.
    pub fn new(graph: &ViewGraph, scale_regularisation: f64) -> Result<Self, SimSyncError> {
        Self::with_multipliers(graph, scale_regularisation, None)
    }

    /// Builds the problem with each correspondence weight multiplied by `multipliers[edge][k]`
    /// (as the GNC loop does). Accumulates per-edge 3x3 sums in one pass over correspondences.
    pub fn with_multipliers(
        graph: &ViewGraph,
        scale_regularisation: f64,
        multipliers: Option<&[Vec<f64>]>,
    ) -> Result<Self, SimSyncError> {
        if !(scale_regularisation >= 0.0 && scale_regularisation.is_finite()) {
            return Err(SimSyncError::InvalidConfig(
                "scale regularisation must be finite and non-negative".into(),
            ));
        }
        let n = graph.num_frames();
        if n == 0 {
            return Err(SimSyncError::Empty);
        }
        let sums: Vec<EdgeSums> = graph
            .edges
            .iter()
            .enumerate()
            .map(|(e, edge)| {
                let mut s = EdgeSums {
                    w: 0.0,
                    p: DVec3::ZERO,
                    q: DVec3::ZERO,
                    pp: DMat3::ZERO,
                    qq: DMat3::ZERO,
                    pq: DMat3::ZERO,
                };
                for (k, c) in edge.correspondences.iter().enumerate() {
                    let w = c.weight * multipliers.map_or(1.0, |m| m[e][k]);
                    let (wp, wq) = (c.p * w, c.q * w);
                    s.w += w;
                    s.p += wp;
                    s.q += wq;
                    s.pp += outer(wp, c.p);
                    s.qq += outer(wq, c.q);
                    s.pq += outer(wp, c.q);
                }
                s
            })
            .collect();
        let mut q1 = Mat::<f64>::zeros(n, n);
        let mut q2 = Mat::<f64>::zeros(3 * n, 3 * n);
        let mut v = Mat::<f64>::zeros(3 * n, n);
        for (edge, s) in graph.edges.iter().zip(&sums) {
            let (i, j) = (edge.i, edge.j);
            q1[(i, i)] += s.w;
            q1[(j, j)] += s.w;
            q1[(i, j)] -= s.w;
            q1[(j, i)] -= s.w;
            add_block(&mut q2, 3 * i, 3 * i, s.pp);
            add_block(&mut q2, 3 * j, 3 * j, s.qq);
            add_block(&mut q2, 3 * i, 3 * j, -s.pq);
            add_block(&mut q2, 3 * j, 3 * i, -s.pq.transpose());
            for r in 0..3 {
                v[(3 * i + r, i)] += s.p[r];
                v[(3 * i + r, j)] -= s.p[r];
                v[(3 * j + r, i)] -= s.q[r];
                v[(3 * j + r, j)] += s.q[r];
            }
        }
        let (c, translation_map) = if n == 1 {
            (q2, Mat::zeros(0, 3))
        } else {
            let q1bar = q1.as_ref().submatrix(1, 1, n - 1, n - 1).to_owned();
            let vbar_t = v
                .as_ref()
                .submatrix(0, 1, 3 * n, n - 1)
                .transpose()
                .to_owned();
            let llt = q1bar.llt(Side::Lower).map_err(|_| {
                SimSyncError::Degenerate(
                    "the weighted translation Laplacian is singular (graph disconnected by zero weights)"
                        .into(),
                )
            })?;
            let y = llt.solve(&vbar_t);
            let mut c = q2 - vbar_t.transpose() * &y;
            let m = 3 * n;
            for r in 0..m {
                for col in r + 1..m {
                    let a = 0.5 * (c[(r, col)] + c[(col, r)]);
                    c[(r, col)] = a;
                    c[(col, r)] = a;
                }
            }
            (c, -y)
        };
        Ok(Self {
            c,
            translation_map,
            scale_regularisation,
        })
    }

    /// Number of frames `N`.
    pub fn num_frames(&self) -> usize {
        self.c.nrows() / 3
    }

    /// The dense symmetric PSD cost matrix `C` (3N x 3N).
    pub fn cost(&self) -> MatRef<'_, f64> {
        self.c.as_ref()
    }

    /// The 3x3 block `C_ij`.
    pub fn cost_block(&self, i: usize, j: usize) -> DMat3 {
        block(self.c.as_ref(), 3 * i, 3 * j)
    }

    /// The translation map `A` ((N-1) x 3N): `[t_2 .. t_N] = X A^T`.
    pub fn translation_map(&self) -> MatRef<'_, f64> {
        self.translation_map.as_ref()
    }

    /// The scale regularisation weight `lambda`.
    pub fn scale_regularisation(&self) -> f64 {
        self.scale_regularisation
    }

    /// Scale penalty `lambda * sum_{i>=2} (s_i^2 - 1)^2` with `s_i^2 = ||X_i||_F^2 / 3`.
    pub fn scale_penalty(&self, x: &[DMat3]) -> f64 {
        self.scale_regularisation
            * x.iter()
                .skip(1)
                .map(|&xi| (sigma(xi) - 1.0).powi(2))
                .sum::<f64>()
    }

    /// The objective `tr(X C X^T) + lambda * sum_{i>=2} (s_i^2 - 1)^2`.
    pub fn objective(&self, x: &[DMat3]) -> f64 {
        let xs = stack(x);
        let g = &xs * &self.c;
        let mut f = 0.0;
        for r in 0..3 {
            for col in 0..xs.ncols() {
                f += xs[(r, col)] * g[(r, col)];
            }
        }
        f + self.scale_penalty(x)
    }

    /// Optimal translations for the linear parts `x` (`t_1 = 0`).
    pub fn translations(&self, x: &[DMat3]) -> Vec<DVec3> {
        let n = x.len();
        let mut t = vec![DVec3::ZERO; n];
        if n > 1 {
            let tbar = stack(x) * self.translation_map.transpose();
            for (j, tj) in t.iter_mut().enumerate().skip(1) {
                *tj = DVec3::new(tbar[(0, j - 1)], tbar[(1, j - 1)], tbar[(2, j - 1)]);
            }
        }
        t
    }
}
