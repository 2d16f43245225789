//! The depth source of footage with neither a depth sensor nor
//! Depth-Anything's weights: structure from motion on the tracks
//! ([`crate::sfm`]), each registered frame's depth at its kept
//! observations. Lifting, SIM-Sync with its certificate and the final
//! bundle adjustment then run on it as on any depth. With guessed
//! intrinsics the focal length is refined on the way and every later stage
//! uses the refined camera. Cached in the stage folder (`triangulated.npy`,
//! `triangulated.json`), keyed by the tracks, the camera and the options.

use std::path::Path;

use super::{DepthInputs, DepthSource, DepthStageOutput};
use crate::geometry::Camera;
use crate::gpu::GpuContext;
use crate::pipeline::{PipelineError, StageCache};
use crate::seeded::fnv1a_bytes;
use crate::sfm::{reconstruct, SfmOptions, SfmReport, SCALE_CONVENTION};
use crate::track::points::VisibleTracks;

/// Depth triangulated from the tracks by incremental structure from motion.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangulatedDepth {
    /// The reconstruction's settings.
    pub options: SfmOptions,
}

const DEPTHS: &str = "triangulated.npy";
const REPORT: &str = "triangulated.json";
/// Lifting's bound in median depths: a point a hundred times farther than
/// the median is a track that slid to the sky or an unconstrained point.
const MAX_DEPTH: f64 = 100.0;

fn err(msg: impl std::fmt::Display) -> PipelineError {
    PipelineError {
        stage: "depth",
        msg: msg.to_string(),
    }
}

/// The visible observations as bytes, for the cache key.
fn tracks_hash(tracks: &VisibleTracks) -> u64 {
    let mut bytes = Vec::with_capacity(12 * tracks.len());
    for (f, obs) in tracks.frames.iter().enumerate() {
        bytes.extend((f as u32).to_le_bytes());
        for o in obs {
            bytes.extend(o.track.to_le_bytes());
            bytes.extend(o.x.to_le_bytes());
            bytes.extend(o.y.to_le_bytes());
        }
    }
    fnv1a_bytes(&bytes)
}

impl DepthSource for TriangulatedDepth {
    fn name(&self) -> String {
        "triangulated from the tracks (incremental structure from motion; scale: median depth 1)"
            .into()
    }

    fn maps(
        &self,
        _: &GpuContext,
        from: &DepthInputs,
        dir: &Path,
        log: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        let (tracks, camera) = (from.tracks, &from.input.camera);
        let o = &SfmOptions {
            refine_focal: self.options.refine_focal || from.input.intrinsics_guessed(),
            ..self.options
        };
        let key = serde_json::json!({
            "tracks_fnv1a": tracks_hash(tracks),
            "camera": [camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
                camera.distortion.k1, camera.distortion.k2, camera.distortion.p1,
                camera.distortion.p2, camera.distortion.k3],
            "max_error_px": o.max_error_px, "min_angle_deg": o.min_angle_deg,
            "min_inliers": o.min_inliers, "homography": o.max_homography_ratio,
            "ransac": o.ransac_iterations, "ba_growth": o.ba_growth, "seed": o.seed,
            "refine_focal": o.refine_focal, "version": 3,
        });
        let mut cache = StageCache::open(dir, "depth", &key).map_err(err)?;
        let t = tracks.frames.len();
        let reused = cache.read(DEPTHS).and_then(|b| decode(&b, tracks).ok());
        let report: Option<serde_json::Value> = cache
            .read(REPORT)
            .and_then(|b| serde_json::from_slice(&b).ok());
        // The refined focal is part of the result: without it the depths
        // are in a camera the later stages would not know.
        let focal = report.as_ref().and_then(|r| r["focal_px"].as_f64());
        if let (Some(depths), Some(focal)) = (reused, focal) {
            log("triangulate: reused the stage's reconstruction");
            let refined = o.refine_focal.then(|| refined(camera, focal));
            return Ok(DepthStageOutput::at_observations(
                depths, MAX_DEPTH, true, report, refined,
            ));
        }
        let sfm = reconstruct(tracks, camera, o, log).map_err(err)?;
        if sfm.report.focal_refined {
            log(&format!(
                "triangulate: focal length refined from the guessed {:.1} px to {:.1} px \
                 ({:.1}° horizontal field of view)",
                camera.fx,
                sfm.report.focal_px,
                2.0 * (0.5 * camera.width as f64 / sfm.report.focal_px)
                    .atan()
                    .to_degrees()
            ));
        }
        let unregistered: Vec<usize> = (0..t).filter(|&f| sfm.views[f].is_none()).collect();
        if !unregistered.is_empty() {
            log(&format!(
                "triangulate: {} frame(s) could not be registered: {}",
                unregistered.len(),
                unregistered
                    .iter()
                    .map(|&f| from.input.stems[f].as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        let depths = sfm.depths(tracks);
        cache.write(DEPTHS, &encode(&depths)).map_err(err)?;
        cache
            .write(REPORT, report_json(&sfm.report).to_string().as_bytes())
            .map_err(err)?;
        Ok(DepthStageOutput::at_observations(
            depths,
            MAX_DEPTH,
            false,
            Some(report_json(&sfm.report)),
            sfm.report
                .focal_refined
                .then(|| refined(camera, sfm.report.focal_px)),
        ))
    }
}

/// `camera` with focal length `fx` (and `fy` scaled alike).
fn refined(camera: &Camera, fx: f64) -> Camera {
    Camera {
        fx,
        fy: camera.fy * fx / camera.fx,
        ..*camera
    }
}

/// What `report.json` says about a triangulation.
pub fn report_json(r: &SfmReport) -> serde_json::Value {
    serde_json::json!({
        "initial_pair": [r.initial_pair.0, r.initial_pair.1],
        "registered": r.registered,
        "points": r.points,
        "observations": r.observations,
        "reprojection_rms_px": r.rms_px,
        "bundle_adjustments": r.bundle_adjustments,
        "focal_px": r.focal_px,
        "focal_refined": r.focal_refined,
        "scale": SCALE_CONVENTION,
    })
}

/// Rows `(frame, observation, depth)` as float64 `.npy`-like f32 triples:
/// frame and observation indices are exact in f32 below 2²⁴.
fn encode(depths: &[Vec<(usize, f64)>]) -> Vec<u8> {
    let mut rows = Vec::new();
    for (f, d) in depths.iter().enumerate() {
        for &(k, z) in d {
            rows.extend([f as f32, k as f32, z as f32]);
        }
    }
    crate::npy::encode_f32(&[rows.len() / 3, 3], &rows)
}

fn decode(bytes: &[u8], tracks: &VisibleTracks) -> Result<Vec<Vec<(usize, f64)>>, String> {
    let (shape, data) = crate::npy::decode_f32(bytes).map_err(|e| e.to_string())?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(format!("shape {shape:?}"));
    }
    let mut out = vec![Vec::new(); tracks.frames.len()];
    for row in data.chunks_exact(3) {
        let (f, k, z) = (row[0] as usize, row[1] as usize, row[2] as f64);
        if f >= out.len() || k >= tracks.frames[f].len() || z.is_nan() || z <= 0.0 {
            return Err(format!("row {row:?} is not an observation"));
        }
        out[f].push((k, z));
    }
    for d in &mut out {
        if !d.windows(2).all(|w| w[0].0 < w[1].0) {
            return Err("observations out of order".into());
        }
    }
    Ok(out)
}
