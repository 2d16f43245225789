//! Absolute and relative pose errors with `evo`'s definitions (evo 1.31):
//! APE translation = ‖p_est − p_ref‖ after alignment, APE rotation = angle of
//! P_est⁻¹ P_ref; RPE over consecutive pose pairs `delta` frames apart,
//! E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j). Alignment is Umeyama's on positions, as
//! `evo_ape --align [--correct_scale]` does.

use faer::Mat;
use glam::{DMat3, DVec3};
use thiserror::Error;

use crate::geometry::{Pose, Trajectory};

/// How the estimate is aligned to the reference before comparing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Alignment {
    /// Compare as given.
    None,
    /// Best rotation and translation (`--align`).
    Se3,
    /// Best rotation, translation and scale (`--align --correct_scale`);
    /// what monocular reconstructions need.
    Sim3,
}

/// Summary statistics of per-pose errors, named as evo names them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the middle two for an even count, like NumPy).
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
}

impl ErrorStats {
    /// Statistics of `errors` (all zero for an empty slice).
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return Self::default();
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 0 {
            0.5 * (sorted[mid - 1] + sorted[mid])
        } else {
            sorted[mid]
        };
        Self {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
        }
    }
}

/// Per-pose errors and their statistics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseErrors {
    /// Translation error per pose (or pose pair), metres of the reference.
    pub translation: Vec<f64>,
    /// Rotation error per pose (or pose pair), degrees.
    pub rotation_deg: Vec<f64>,
    /// Statistics of `translation`.
    pub translation_stats: ErrorStats,
    /// Statistics of `rotation_deg`.
    pub rotation_stats: ErrorStats,
}

impl PoseErrors {
    fn from(translation: Vec<f64>, rotation_deg: Vec<f64>) -> Self {
        Self {
            translation_stats: ErrorStats::of(&translation),
            rotation_stats: ErrorStats::of(&rotation_deg),
            translation,
            rotation_deg,
        }
    }
}

/// Evaluation failures.
#[derive(Debug, Error, PartialEq)]
pub enum EvalError {
    /// The trajectories have different lengths (associate them first).
    #[error(
        "reference has {reference} poses, estimate {estimate}: associate them by timestamp first"
    )]
    LengthMismatch {
        /// Poses in the reference.
        reference: usize,
        /// Poses in the estimate.
        estimate: usize,
    },
    /// Alignment needs at least three non-collinear positions.
    #[error("alignment needs at least 3 non-collinear positions")]
    Degenerate,
    /// The relative error's frame distance leaves no pair to compare.
    #[error("the relative pose error over {delta} frames needs at least {} poses, there are {poses}: use a delta from 1 to {}", delta + 1, poses.saturating_sub(1).max(1))]
    Delta {
        /// The asked frame distance.
        delta: usize,
        /// Poses available.
        poses: usize,
    },
}

/// Umeyama's least-squares similarity `y ≈ s R x + t`; scale fixed to 1
/// unless `with_scale`.
pub fn umeyama(
    x: &[DVec3],
    y: &[DVec3],
    with_scale: bool,
) -> Result<(DMat3, DVec3, f64), EvalError> {
    let n = x.len();
    if n < 3 || y.len() != n {
        return Err(EvalError::Degenerate);
    }
    let mean = |v: &[DVec3]| v.iter().copied().sum::<DVec3>() / n as f64;
    let (mx, my) = (mean(x), mean(y));
    let sigma_x = x.iter().map(|p| (*p - mx).length_squared()).sum::<f64>() / n as f64;
    let mut cov = Mat::<f64>::zeros(3, 3);
    for (a, b) in x.iter().zip(y) {
        let (dx, dy) = (*a - mx, *b - my);
        for r in 0..3 {
            for c in 0..3 {
                cov[(r, c)] += dy[r] * dx[c] / n as f64;
            }
        }
    }
    let svd = cov.svd().map_err(|_| EvalError::Degenerate)?;
    let (u, d, v) = (svd.U(), svd.S().column_vector(), svd.V());
    if (0..3).filter(|&i| d[i] > f64::EPSILON).count() < 2 {
        return Err(EvalError::Degenerate);
    }
    let to_glam = |m: faer::MatRef<'_, f64>| {
        DMat3::from_cols(
            DVec3::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
            DVec3::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
            DVec3::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
        )
    };
    let (u, v) = (to_glam(u), to_glam(v));
    let flip = if u.determinant() * v.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let s = DMat3::from_diagonal(DVec3::new(1.0, 1.0, flip));
    let r = u * s * v.transpose();
    let scale = if with_scale {
        (d[0] + d[1] + flip * d[2]) / sigma_x
    } else {
        1.0
    };
    Ok((r, my - scale * (r * mx), scale))
}

/// `est` aligned to `reference` (positions scaled, then rotated and shifted).
pub fn align(
    reference: &Trajectory,
    est: &Trajectory,
    alignment: Alignment,
) -> Result<Trajectory, EvalError> {
    check_lengths(reference, est)?;
    if alignment == Alignment::None {
        return Ok(est.clone());
    }
    let pos = |t: &Trajectory| t.poses.iter().map(|p| p.translation).collect::<Vec<_>>();
    let (r, t, s) = umeyama(&pos(est), &pos(reference), alignment == Alignment::Sim3)?;
    Ok(Trajectory {
        timestamps: est.timestamps.clone(),
        poses: est
            .poses
            .iter()
            .map(|p| Pose {
                rotation: r * p.rotation,
                translation: r * (s * p.translation) + t,
            })
            .collect(),
    })
}

fn check_lengths(reference: &Trajectory, est: &Trajectory) -> Result<(), EvalError> {
    if reference.len() != est.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: est.len(),
        });
    }
    Ok(())
}

/// Absolute pose error after `alignment` (evo_ape).
pub fn absolute_error(
    reference: &Trajectory,
    est: &Trajectory,
    alignment: Alignment,
) -> Result<PoseErrors, EvalError> {
    let aligned = align(reference, est, alignment)?;
    let (mut t, mut r) = (Vec::new(), Vec::new());
    for (q, p) in reference.poses.iter().zip(&aligned.poses) {
        t.push((p.translation - q.translation).length());
        r.push(p.relative_to(q).angle_deg());
    }
    Ok(PoseErrors::from(t, r))
}

/// Relative pose error over pairs `delta` frames apart (consecutive pairs
/// 0–delta, delta–2delta, …, as evo_rpe with `--delta_unit f`); scale
/// matters, so align a monocular estimate first.
pub fn relative_error(
    reference: &Trajectory,
    est: &Trajectory,
    delta: usize,
) -> Result<PoseErrors, EvalError> {
    check_lengths(reference, est)?;
    // A zero delta used to be read as 1, a delta past the end as a perfect
    // score over no pairs: both are errors.
    if delta == 0 || delta >= reference.len() {
        return Err(EvalError::Delta {
            delta,
            poses: reference.len(),
        });
    }
    let (mut t, mut r) = (Vec::new(), Vec::new());
    let ids: Vec<usize> = (0..reference.len()).step_by(delta).collect();
    for w in ids.windows(2) {
        let (i, j) = (w[0], w[1]);
        let q = reference.poses[i].relative_to(&reference.poses[j]);
        let p = est.poses[i].relative_to(&est.poses[j]);
        let e = q.relative_to(&p);
        t.push(e.translation.length());
        r.push(e.angle_deg());
    }
    Ok(PoseErrors::from(t, r))
}
