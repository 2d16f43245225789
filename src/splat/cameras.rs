//! Named cameras for rendering and viewing a splat scene: a COLMAP model, a
//! `transforms.json`, or a TUM trajectory with intrinsics: the one camera
//! loader `render` and `view` share (training reads the same files through
//! [`super::scene`], with their images).

use std::path::Path;

use crate::datasets::tum::read_calibration;
use crate::export::{ColmapModel, NerfstudioTransforms};
use crate::fileio::FileError;
use crate::geometry::{Camera, Distortion, Pose, Trajectory};

/// A named view: image name, intrinsics (OpenCV convention), camera-to-world pose.
pub type NamedCamera = (String, Camera, Pose);

/// Named camera views read from `path`: a COLMAP model folder, a
/// transforms.json (or a folder holding one), or a TUM trajectory with
/// `intrinsics` (a calibration.txt, or fx,fy,cx,cy) and `size`.
pub fn load_cameras(
    path: &Path,
    intrinsics: Option<&str>,
    size: Option<(u32, u32)>,
) -> Result<Vec<NamedCamera>, FileError> {
    let path = &path.to_path_buf();
    if let Some(dir) = path.is_dir().then(|| ColmapModel::find(path)).flatten() {
        let m = ColmapModel::read(&dir)?;
        return m
            .images
            .iter()
            .map(|img| Ok((img.name.clone(), m.camera_of(img, &dir)?, img.pose)))
            .collect();
    }
    let json = if path.is_dir() {
        path.join("transforms.json")
    } else {
        path.clone()
    };
    if json.extension().is_some_and(|e| e == "json") {
        let t = NerfstudioTransforms::read(&json)?;
        return Ok(t
            .frames
            .iter()
            .map(|f| {
                let name = Path::new(&f.file_path)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| f.file_path.clone());
                (name, *f.camera_or(&t.camera), f.pose)
            })
            .collect());
    }
    let traj = Trajectory::read_any(path)?;
    let bad = |msg: String| FileError::invalid(path, msg);
    let Some(spec) = intrinsics else {
        return Err(bad(
            "a trajectory needs --intrinsics (calibration.txt, or fx,fy,cx,cy with --size)".into(),
        ));
    };
    let camera = if Path::new(spec).is_file() {
        let (w, h) =
            size.ok_or_else(|| bad("--size WxH is needed with a calibration.txt".into()))?;
        read_calibration(Path::new(spec), w, h)?
    } else {
        let v: Vec<f64> = spec
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                bad(format!(
                    "--intrinsics '{spec}': expected a file or fx,fy,cx,cy"
                ))
            })?;
        let [fx, fy, cx, cy] = v[..] else {
            return Err(bad(format!("--intrinsics '{spec}': expected fx,fy,cx,cy")));
        };
        let (width, height) =
            size.ok_or_else(|| bad("--size WxH is needed with --intrinsics fx,fy,cx,cy".into()))?;
        Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: Distortion::default(),
        }
    };
    camera
        .validate()
        .map_err(|e| bad(format!("--intrinsics '{spec}': {e}")))?;
    Ok(traj
        .poses
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("frame_{i:06}.png"), camera, *p))
        .collect())
}
