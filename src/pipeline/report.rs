//! What a run reports (`report.json`), and the trajectory's errors
//! against the input's ground truth.

use std::path::Path;

use super::{err, PipelineError};
use crate::eval::{absolute_error, relative_error, Alignment};
use crate::geometry::{Camera, Trajectory};
use crate::lift::LiftStats;
use crate::pose::refine::RefineReport;
use crate::sfm::link::LinkReport;

/// Trajectory errors against the ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseAccuracy {
    /// ATE RMSE (Sim(3)-aligned), in metres of the ground truth.
    pub ate: f64,
    /// The ground-truth path length.
    pub path: f64,
    /// RPE over 10 frames: rotation RMSE in degrees and translation RMSE
    /// (`None` with 10 frames or fewer).
    pub rpe10: Option<(f64, f64)>,
}

/// What a run reports (`report.json`).
#[derive(Clone, Debug, Default)]
pub struct RunReport {
    /// Frames.
    pub frames: usize,
    /// The input in words, the tracker, the depth source, and where the
    /// intrinsics came from.
    pub sources: Vec<(&'static str, String)>,
    /// The camera used.
    pub camera: Option<Camera>,
    /// Seconds per stage, in order.
    pub seconds: Vec<(&'static str, f64)>,
    /// Whether each stage was reused from the cache.
    pub reused: Vec<(&'static str, bool)>,
    /// Tracks in all, chunks, and tracks linked across chunk boundaries.
    pub tracks: (usize, usize, usize),
    /// Gaps between consecutive frames the tracker did not follow: the two
    /// frames' stems, the tracks they shared, and the SIFT tracks added.
    pub bridges: Vec<(String, String, usize, usize)>,
    /// Lifting's filter counts.
    pub lift: LiftStats,
    /// SIM-Sync's certificate: smallest eigenvalue, duality gap, certified.
    pub certificate: Option<(f64, f64, bool)>,
    /// GNC in the global solve (the chain baseline estimates its own): the
    /// noise bound used, whether it was estimated, inlier and all
    /// correspondences.
    pub gnc: Option<(f64, bool, usize, usize)>,
    /// Frames posed.
    pub posed: usize,
    /// The frames left unposed (sharing too few tracks with the rest), by stem.
    pub unposed: Vec<String>,
    /// The files this run wrote, relative to its folder (the stage caches aside).
    pub outputs: Vec<String>,
    /// The global solve's errors, when the input has ground truth.
    pub errors: Option<PoseAccuracy>,
    /// Bundle adjustment's reprojection RMS before and after, when it ran.
    pub refine: Option<RefineReport>,
    /// What loop linking found, when it ran.
    pub links: Option<LinkReport>,
    /// SIM-Sync's own errors before bundle adjustment, when it ran.
    pub simsync: Option<PoseAccuracy>,
    /// The baseline the global solve should beat: robust pairwise
    /// alignments of consecutive frames, chained.
    pub chain: Option<PoseAccuracy>,
    /// Held-out PSNR and SSIM of the splats.
    pub splat_quality: Option<(f64, f64)>,
    /// Splats.
    pub splats: usize,
    /// The depth source's own summary (a triangulation's frames, points,
    /// reprojection error and scale convention).
    pub depth: Option<serde_json::Value>,
}

impl RunReport {
    /// The run in a few lines for the terminal: frames posed, pose errors
    /// where there is ground truth, the certificate, the splats' held-out
    /// quality, seconds per stage, and the top-level outputs under `out`.
    pub fn summary(&self, out: &Path) -> String {
        let mut lines = vec![format!("\n{} frames, {} posed", self.frames, self.posed)];
        let errors = [
            ("poses", &self.errors),
            ("chain of pairwise alignments (baseline)", &self.chain),
        ];
        for (name, e) in errors {
            let Some(e) = e else { continue };
            let rpe = e.rpe10.map(|(r, t)| {
                format!("; RPE over 10 frames: rotation {r:.4} deg, translation {t:.4} m")
            });
            lines.push(format!(
                "{name}: ATE (Sim(3)-aligned) {:.4} m = {:.3} % of the {:.2} m path{}",
                e.ate,
                100.0 * e.ate / e.path,
                e.path,
                rpe.unwrap_or_default()
            ));
        }
        if let Some((lm, _, c)) = self.certificate {
            let verdict = if c {
                "certified optimal"
            } else {
                "not certified"
            };
            lines.push(format!("SIM-Sync certificate: λ_min {lm:.3e}, {verdict}"));
        }
        if let Some((p, s)) = self.splat_quality {
            let n = self.splats;
            lines.push(format!("splats: {n}, held-out PSNR {p:.2} dB, SSIM {s:.4}"));
        }
        for (stage, s) in &self.seconds {
            lines.push(format!("  {stage:<10} {s:8.1} s"));
        }
        // The top-level outputs this run wrote (a folder's files counted once).
        let mut shown: Vec<String> = Vec::new();
        for rel in &self.outputs {
            let top = match rel.split_once('/') {
                Some((dir, _)) => format!("{dir}/"),
                None => rel.clone(),
            };
            if !shown.contains(&top) {
                shown.push(top);
            }
        }
        lines.push(format!(
            "outputs in {}: {}",
            out.display(),
            shown.join(", ")
        ));
        lines.join("\n")
    }

    /// The report as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let l = &self.lift;
        let errors = |e: &Option<PoseAccuracy>| {
            e.map(|e| {
                json!({
                    "ate_rmse_m": e.ate, "path_length_m": e.path,
                    "ate_percent_of_path": 100.0 * e.ate / e.path.max(1e-12),
                    "rpe10_rotation_deg": e.rpe10.map(|r| r.0),
                    "rpe10_translation_m": e.rpe10.map(|r| r.1),
                })
            })
        };
        let map = |v: Vec<(&'static str, serde_json::Value)>| {
            v.into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect::<serde_json::Map<_, _>>()
        };
        json!({
            "frames": self.frames,
            "sources": map(self.sources.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "camera": self.camera.map(|c| json!({
                "width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                "k1_k2_p1_p2_k3": [c.distortion.k1, c.distortion.k2, c.distortion.p1, c.distortion.p2, c.distortion.k3],
            })),
            "seconds": map(self.seconds.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "reused": map(self.reused.iter().map(|(k, v)| (*k, json!(v))).collect()),
            "tracks": {"tracks": self.tracks.0, "chunks": self.tracks.1, "linked_across_chunks": self.tracks.2,
                "gaps": self.bridges.iter().map(|(a, b, shared, sift)| json!({"after": a, "before": b,
                    "shared_tracks": shared, "sift_tracks": sift})).collect::<Vec<_>>()},
            "lift": {"observations": l.observations, "no_depth": l.no_depth, "too_far": l.too_far,
                     "discontinuity": l.discontinuity, "two_view": l.two_view, "kept": l.kept},
            "certificate": self.certificate.map(|(lm, gap, c)| json!({"lambda_min": lm, "gap": gap, "certified": c})),
            "gnc": self.gnc.map(|(bound, estimated, inliers, all)| json!({"noise_bound": bound,
                "estimated": estimated, "inliers": inliers, "correspondences": all})),
            "posed_frames": self.posed,
            "unposed_frames": self.unposed,
            "outputs": self.outputs,
            "poses": errors(&self.errors),
            "chain_baseline": errors(&self.chain),
            "simsync_before_refinement": errors(&self.simsync),
            "refinement": self.refine.map(|r| json!({"rms_px_before": r.rms_px.0, "rms_px_after": r.rms_px.1,
                "iterations": r.iterations, "observations": r.observations.0, "inliers": r.observations.1})),
            "loop_links": self.links.map(|k| json!({"candidates": k.candidates, "occluded": k.occluded,
                "rejected": k.rejected, "unverified": k.unverified, "linked": k.linked, "tracks": k.tracks, "frame_pairs": k.frame_pairs,
                "median_offset_px": k.median_offset_px})),
            "ate_percent_of_path": self.errors.map(|e| 100.0 * e.ate / e.path.max(1e-12)),
            "held_out_psnr": self.splat_quality.map(|q| q.0), "held_out_ssim": self.splat_quality.map(|q| q.1),
            "splats": self.splats,
            "depth": self.depth,
        })
    }
}

/// ATE (Sim(3)-aligned) and RPE over 10 frames of `estimate` against
/// `gt`, with the evaluation figure written to `plot` when given; `None`
/// when fewer than 3 poses associate.
pub fn evaluate(
    gt: &Trajectory,
    estimate: &Trajectory,
    plot: Option<&Path>,
) -> Result<Option<PoseAccuracy>, PipelineError> {
    let e = err("evaluation");
    let (reference, est) = gt.associate(estimate, 0.02);
    if reference.len() < 3 {
        return Ok(None);
    }
    let ape = absolute_error(&reference, &est, Alignment::Sim3).map_err(|x| e(x.to_string()))?;
    let path = reference
        .poses
        .windows(2)
        .map(|w| (w[1].translation - w[0].translation).length())
        .sum();
    let aligned =
        crate::eval::align(&reference, &est, Alignment::Sim3).map_err(|x| e(x.to_string()))?;
    let rpe10 = if reference.len() > 10 {
        let rpe = relative_error(&reference, &aligned, 10).map_err(|x| e(x.to_string()))?;
        Some((rpe.rotation_stats.rmse, rpe.translation_stats.rmse))
    } else {
        None
    };
    if let Some(plot) = plot {
        crate::eval::plot::write_plot(
            plot,
            &reference,
            &aligned,
            &ape.translation,
            "estimate vs ground truth (Sim(3) aligned)",
        )
        .map_err(|x| e(x.to_string()))?;
    }
    Ok(Some(PoseAccuracy {
        ate: ape.translation_stats.rmse,
        path,
        rpe10,
    }))
}
