//! SIM-Sync: certifiably optimal Sim(3) synchronisation from lifted 3D correspondences.
//!
//! Pipeline ([`synchronize`]): build the [`ViewGraph`] from per-frame lifted points and track ids,
//! build the [`SyncProblem`] (translations eliminated, dense cost `C`), solve it with a
//! [`Solver`] (the fast [`Solver::Staircase`] or the [`Solver::Clarabel`] SDP reference),
//! optionally inside a GNC-TLS outlier loop, check the dual [`Certificate`], and output per-frame
//! [`Sim3`] poses, the fused point cloud and a [`SolveReport`].
//!
//! Gauge: the first frame of each connected component is the world frame (`X_1 = I`, `t_1 = 0`).

mod bcd;
mod certificate;
mod clarabel_ref;
mod gnc;
mod graph;
mod linalg;
mod newton;
mod output;
mod problem;
mod rounding;
mod staircase;

use std::time::{Duration, Instant};

use glam::DMat3;

pub use crate::geometry::Sim3;
pub use certificate::{certify, Certificate};
pub use clarabel_ref::ClarabelOptions;
pub use gnc::{GncOptions, GncReport, GncScope, ESTIMATED_BOUND_PER_MEDIAN};
pub use graph::{Correspondence, Edge, FrameObservations, GraphConfig, GraphSummary, ViewGraph};
pub use newton::NewtonOptions;
pub use output::FusedPoint;
pub use problem::SyncProblem;
pub use rounding::{round_gram, Rounded};
pub use staircase::StaircaseOptions;

/// Errors of SIM-Sync.
#[derive(Debug, thiserror::Error)]
pub enum SimSyncError {
    /// No frames were given.
    #[error("no frames")]
    Empty,
    /// A per-point array of a frame has the wrong length.
    #[error("frame {frame}: {points} points but {values} track ids or weights")]
    LengthMismatch {
        /// Input frame index.
        frame: usize,
        /// Number of points.
        points: usize,
        /// Length of the mismatching array.
        values: usize,
    },
    /// A point is not finite or its weight is negative or not finite.
    #[error("frame {frame}: point {index} is not finite or has an invalid weight")]
    InvalidObservation {
        /// Input frame index.
        frame: usize,
        /// Point index in the frame.
        index: usize,
    },
    /// A track id appears twice in one frame.
    #[error("frame {frame}: track {track} appears more than once")]
    DuplicateTrack {
        /// Input frame index.
        frame: usize,
        /// The repeated track id.
        track: u32,
    },
    /// The view graph has several connected components and the policy is to reject it, or GNC's
    /// outlier rejection disconnected it.
    #[error("the view graph has {} connected components (input frame indices): {components:?}", components.len())]
    Disconnected {
        /// Input frame indices of each component.
        components: Vec<Vec<usize>>,
    },
    /// The problem is numerically degenerate.
    #[error("degenerate problem: {0}")]
    Degenerate(String),
    /// A dense factorisation failed.
    #[error("linear algebra failure: {0}")]
    LinearAlgebra(String),
    /// The clarabel reference solver failed.
    #[error("clarabel reference solver: {0}")]
    Reference(String),
    /// The problem is too large for the clarabel reference solver.
    #[error("{frames} frames exceed the clarabel reference limit of {limit}")]
    ReferenceTooLarge {
        /// Frames of the problem.
        frames: usize,
        /// Configured limit.
        limit: usize,
    },
    /// A setting is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
}

/// Solution of one [`SyncSolver::solve`] call.
#[derive(Debug, Clone)]
pub struct SolverOutput {
    /// Scaled rotations `X_i = s_i R_i` (`X_1 = I`).
    pub x: Vec<DMat3>,
    /// Certificate at `x`.
    pub certificate: Certificate,
    /// Solver iterations (Newton steps and BCD sweeps, or interior-point iterations).
    pub iterations: usize,
    /// Staircase escapes (rank increases) taken.
    pub escapes: usize,
    /// Optimal value of the SDP relaxation, when the solver computes it.
    pub sdp_objective: Option<f64>,
    /// Fourth over first eigenvalue of the SDP solution `Z` (about 0 when the relaxation is tight,
    /// i.e. `rank(Z) = 3`), when the solver computes `Z`.
    pub sdp_rank_ratio: Option<f64>,
    /// Time spent in certificate checks.
    pub certificate_time: Duration,
}

/// A SIM-Sync solver.
pub trait SyncSolver {
    /// Short name for reports.
    fn name(&self) -> &'static str;
    /// Solves `problem` (optionally warm-started) and certifies the result with the relative
    /// tolerance `certificate_tolerance`.
    fn solve(
        &self,
        problem: &SyncProblem,
        warm_start: Option<&[DMat3]>,
        certificate_tolerance: f64,
    ) -> Result<SolverOutput, SimSyncError>;
    /// Solves without a certificate (used inside the GNC loop).
    fn solve_uncertified(
        &self,
        problem: &SyncProblem,
        warm_start: Option<&[DMat3]>,
    ) -> Result<Vec<DMat3>, SimSyncError>;
}

/// The available solvers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// Fast: Riemannian staircase from rank 3 with Newton, escapes by block-coordinate descent.
    Staircase(StaircaseOptions),
    /// Reference: the SDP relaxation solved by clarabel, then rounded.
    Clarabel(ClarabelOptions),
}

impl Default for Solver {
    fn default() -> Self {
        Self::Staircase(StaircaseOptions::default())
    }
}

impl SyncSolver for Solver {
    fn name(&self) -> &'static str {
        match self {
            Self::Staircase(_) => "staircase",
            Self::Clarabel(_) => "clarabel",
        }
    }

    fn solve(
        &self,
        problem: &SyncProblem,
        warm_start: Option<&[DMat3]>,
        certificate_tolerance: f64,
    ) -> Result<SolverOutput, SimSyncError> {
        match self {
            Self::Staircase(options) => {
                let r = staircase::solve(problem, warm_start, options, certificate_tolerance)?;
                Ok(SolverOutput {
                    x: r.x,
                    certificate: r.certificate,
                    iterations: r.iterations,
                    escapes: r.escapes,
                    sdp_objective: None,
                    sdp_rank_ratio: None,
                    certificate_time: r.certificate_time,
                })
            }
            Self::Clarabel(options) => {
                let sdp = clarabel_ref::solve_sdp(problem, options)?;
                let rounded = round_gram(sdp.z.as_ref())?;
                let start = Instant::now();
                let certificate = certify(problem, &rounded.x, certificate_tolerance)?;
                Ok(SolverOutput {
                    x: rounded.x,
                    certificate,
                    iterations: sdp.iterations,
                    escapes: 0,
                    sdp_objective: Some(sdp.objective),
                    sdp_rank_ratio: Some(rounded.rank_ratio),
                    certificate_time: start.elapsed(),
                })
            }
        }
    }

    fn solve_uncertified(
        &self,
        problem: &SyncProblem,
        warm_start: Option<&[DMat3]>,
    ) -> Result<Vec<DMat3>, SimSyncError> {
        match self {
            Self::Staircase(options) => Ok(staircase::local_solve(problem, warm_start, options)?.0),
            Self::Clarabel(options) => {
                Ok(round_gram(clarabel_ref::solve_sdp(problem, options)?.z.as_ref())?.x)
            }
        }
    }
}

/// What to do when the view graph is disconnected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DisconnectedPolicy {
    /// Return [`SimSyncError::Disconnected`] naming the components.
    #[default]
    Reject,
    /// Solve each connected component on its own (each in its own world frame).
    PerComponent,
}

/// Settings of [`synchronize`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimSyncConfig {
    /// View-graph rule.
    pub graph: GraphConfig,
    /// Solver.
    pub solver: Solver,
    /// Scale regularisation `lambda` of `lambda * sum_{i>=2} (s_i^2 - 1)^2` (0 disables it).
    pub scale_regularisation: f64,
    /// GNC-TLS outlier rejection, off when `None`.
    pub gnc: Option<GncOptions>,
    /// Disconnected view graphs.
    pub disconnected: DisconnectedPolicy,
    /// Relative certificate tolerance: certified iff `lambda_min(S) >= -tol * max(1, ||C||_F)`.
    pub certificate_tolerance: f64,
}

impl Default for SimSyncConfig {
    fn default() -> Self {
        Self {
            graph: GraphConfig::default(),
            solver: Solver::default(),
            scale_regularisation: 0.0,
            gnc: None,
            disconnected: DisconnectedPolicy::Reject,
            certificate_tolerance: 1e-9,
        }
    }
}

/// Wall-clock time of each phase.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTimings {
    /// View graph and cost matrix construction (with GNC: the view graph only).
    pub construction: Duration,
    /// Solver (including the GNC loop and its weighted cost matrices), excluding certificate
    /// checks.
    pub solve: Duration,
    /// Certificate checks.
    pub certificate: Duration,
    /// Rounding to poses, translations and point fusion.
    pub output: Duration,
}

/// Report of one solved component.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// Solver name.
    pub solver: &'static str,
    /// Certificate at the returned poses: objective, bound, gap, `lambda_min(S)`, flag, tolerance.
    pub certificate: Certificate,
    /// Optimal SDP value when the solver computes it (clarabel).
    pub sdp_objective: Option<f64>,
    /// `lambda_4 / lambda_1` of the SDP solution when the solver computes it (clarabel).
    pub sdp_rank_ratio: Option<f64>,
    /// Solver iterations of the final solve.
    pub iterations: usize,
    /// Staircase escapes of the final solve.
    pub escapes: usize,
    /// GNC summary, when enabled.
    pub gnc: Option<GncReport>,
    /// Time per phase.
    pub timings: PhaseTimings,
}

/// The result for one connected component.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Input frame index of each pose.
    pub frames: Vec<usize>,
    /// Frame-to-world Sim(3) of each frame (world = the component's first frame).
    pub poses: Vec<Sim3>,
    /// Per-correspondence GNC weights (edge, correspondence) when GNC ran.
    pub weights: Option<Vec<Vec<f64>>>,
    /// Fused point cloud over the component's frames, sorted by track id; with GNC, observations
    /// whose correspondences were all rejected are left out.
    pub points: Vec<FusedPoint>,
    /// Frames, edges and correspondences of the component's view graph.
    pub graph: GraphSummary,
    /// Objective, bound, certificate and timings.
    pub report: SolveReport,
}

/// Runs SIM-Sync on all frames: one [`Reconstruction`] per connected component (a single one
/// unless [`DisconnectedPolicy::PerComponent`] is chosen).
pub fn synchronize(
    frames: &[FrameObservations],
    config: &SimSyncConfig,
) -> Result<Vec<Reconstruction>, SimSyncError> {
    let start = Instant::now();
    let graph = ViewGraph::build(frames, &config.graph)?;
    let graph_time = start.elapsed();
    let components = graph.components();
    if config.disconnected == DisconnectedPolicy::Reject {
        graph.ensure_connected(None)?;
    }
    if components.len() == 1 {
        let mut rec = solve_graph(frames, &graph, config)?;
        rec.report.timings.construction += graph_time;
        return Ok(vec![rec]);
    }
    components
        .iter()
        .map(|members| {
            let mut rec = solve_graph(frames, &graph.subgraph(members), config)?;
            rec.report.timings.construction += graph_time / components.len() as u32;
            Ok(rec)
        })
        .collect()
}

/// Solves one connected view graph built from `frames` (see [`ViewGraph::build`]; `graph.frames`
/// index into `frames`). A disconnected graph gives [`SimSyncError::Disconnected`].
pub fn solve_graph(
    frames: &[FrameObservations],
    graph: &ViewGraph,
    config: &SimSyncConfig,
) -> Result<Reconstruction, SimSyncError> {
    graph.ensure_connected(None)?;
    let start = Instant::now();
    let solver = &config.solver;
    let (problem, warm, weights, gnc_report, construction) = match &config.gnc {
        None => {
            let problem = SyncProblem::new(graph, config.scale_regularisation)?;
            (problem, None, None, None, start.elapsed())
        }
        Some(options) => {
            // GNC builds its weighted problems itself; their construction counts as solve time.
            let outcome = gnc::gnc(graph, config.scale_regularisation, options, |p, init| {
                solver.solve_uncertified(p, init)
            })?;
            (
                outcome.problem,
                Some(outcome.x),
                Some(outcome.weights),
                Some(outcome.report),
                Duration::ZERO,
            )
        }
    };
    let out = solver.solve(&problem, warm.as_deref(), config.certificate_tolerance)?;
    let solve = start
        .elapsed()
        .saturating_sub(out.certificate_time + construction);
    let start = Instant::now();
    let translations = problem.translations(&out.x);
    let poses: Vec<Sim3> = out
        .x
        .iter()
        .zip(&translations)
        .map(|(&xi, &t)| {
            let (scale, rotation) = linalg::project_scaled_rotation(xi);
            Sim3 {
                scale,
                rotation,
                translation: t,
            }
        })
        .collect();
    let rejected = weights
        .as_ref()
        .map(|w| output::rejected_observations(graph, w))
        .unwrap_or_default();
    let points = output::fuse(frames, graph, &poses, &rejected);
    let output_time = start.elapsed();
    Ok(Reconstruction {
        frames: graph.frames.clone(),
        poses,
        weights,
        points,
        graph: graph.summary(),
        report: SolveReport {
            solver: solver.name(),
            certificate: out.certificate,
            sdp_objective: out.sdp_objective,
            sdp_rank_ratio: out.sdp_rank_ratio,
            iterations: out.iterations,
            escapes: out.escapes,
            gnc: gnc_report,
            timings: PhaseTimings {
                construction,
                solve,
                certificate: out.certificate_time,
                output: output_time,
            },
        },
    })
}
