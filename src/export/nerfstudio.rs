//! nerfstudio's `transforms.json`: shared OPENCV intrinsics and one
//! camera-to-world `transform_matrix` per frame in OpenGL camera axes
//! (x right, y up, z backward), i.e. OpenCV's y and z axes negated.

use std::path::Path;

use glam::{DMat3, DMat4, DVec4};
use serde_json::{json, Value};

use crate::fileio::{read_text, write_atomically, FileError};
use crate::geometry::camera::{Camera, Distortion};
use crate::geometry::Pose;

/// nerfstudio (like COLMAP, from which its files usually come) puts the
/// top-left pixel's centre at (0.5, 0.5), this crate (OpenCV) at (0, 0).
const PIXEL_CENTRE: f64 = 0.5;

/// One frame: its image and camera-to-world pose (OpenCV axes, as everywhere in this crate).
#[derive(Clone, Debug, PartialEq)]
pub struct NerfstudioFrame {
    /// Image path relative to the JSON file.
    pub file_path: String,
    /// Camera-to-world pose, OpenCV camera axes.
    pub pose: Pose,
}

/// A `transforms.json` with one shared camera.
#[derive(Clone, Debug, PartialEq)]
pub struct NerfstudioTransforms {
    /// Shared intrinsics and distortion.
    pub camera: Camera,
    /// Frames.
    pub frames: Vec<NerfstudioFrame>,
    /// Optional initial point cloud (`ply_file_path`, relative to the JSON file).
    pub ply_file_path: Option<String>,
}

/// Camera-to-world in OpenGL axes from an OpenCV camera-to-world pose:
/// the rotation's y and z columns negated.
pub fn opencv_to_opengl(pose: &Pose) -> DMat4 {
    let r = pose.rotation;
    DMat4::from_cols(
        r.x_axis.extend(0.0),
        (-r.y_axis).extend(0.0),
        (-r.z_axis).extend(0.0),
        pose.translation.extend(1.0),
    )
}

/// The inverse of [`opencv_to_opengl`].
pub fn opengl_to_opencv(m: &DMat4) -> Pose {
    Pose {
        rotation: DMat3::from_cols(
            m.x_axis.truncate(),
            -m.y_axis.truncate(),
            -m.z_axis.truncate(),
        ),
        translation: m.w_axis.truncate(),
    }
}

impl NerfstudioTransforms {
    /// The JSON document.
    pub fn to_json(&self) -> Value {
        let c = &self.camera;
        let d = c.distortion;
        let frames: Vec<Value> = self
            .frames
            .iter()
            .map(|f| {
                let m = opencv_to_opengl(&f.pose);
                let rows: Vec<[f64; 4]> = (0..4).map(|r| m.row(r).to_array()).collect();
                json!({ "file_path": f.file_path, "transform_matrix": rows })
            })
            .collect();
        let mut doc = json!({
            "camera_model": "OPENCV",
            "fl_x": c.fx, "fl_y": c.fy, "cx": c.cx + PIXEL_CENTRE, "cy": c.cy + PIXEL_CENTRE,
            "w": c.width, "h": c.height,
            "k1": d.k1, "k2": d.k2, "k3": d.k3, "p1": d.p1, "p2": d.p2,
            "frames": frames,
        });
        if let Some(p) = &self.ply_file_path {
            doc["ply_file_path"] = json!(p);
        }
        doc
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<(), FileError> {
        let text = serde_json::to_string_pretty(&self.to_json()).expect("JSON values serialise");
        write_atomically(path, text.as_bytes())
    }

    /// Reads a file with top-level (shared) intrinsics.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let doc: Value = serde_json::from_str(&read_text(path)?)
            .map_err(|e| FileError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
        let bad = |msg: String| FileError::invalid(path, msg);
        let num = |v: &Value, key: &str| -> Result<f64, FileError> {
            v.get(key)
                .and_then(Value::as_f64)
                .ok_or_else(|| bad(format!("missing or non-numeric '{key}'")))
        };
        let opt = |key: &str| doc.get(key).and_then(Value::as_f64).unwrap_or(0.0);
        let camera = Camera {
            width: num(&doc, "w")? as u32,
            height: num(&doc, "h")? as u32,
            fx: num(&doc, "fl_x")?,
            fy: num(&doc, "fl_y")?,
            cx: num(&doc, "cx")? - PIXEL_CENTRE,
            cy: num(&doc, "cy")? - PIXEL_CENTRE,
            distortion: Distortion {
                k1: opt("k1"),
                k2: opt("k2"),
                p1: opt("p1"),
                p2: opt("p2"),
                k3: opt("k3"),
            },
        };
        let list = doc
            .get("frames")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("missing 'frames' array".into()))?;
        let mut frames = Vec::new();
        for (i, f) in list.iter().enumerate() {
            let file_path = f
                .get("file_path")
                .and_then(Value::as_str)
                .ok_or_else(|| bad(format!("frame {i}: missing 'file_path'")))?
                .to_string();
            let rows = f
                .get("transform_matrix")
                .and_then(Value::as_array)
                .filter(|r| r.len() == 4)
                .ok_or_else(|| bad(format!("frame {i}: 'transform_matrix' is not 4 rows")))?;
            let mut m = [[0.0; 4]; 4];
            for (r, row) in rows.iter().enumerate() {
                let row = row
                    .as_array()
                    .filter(|x| x.len() == 4)
                    .ok_or_else(|| bad(format!("frame {i}: row {r} is not 4 numbers")))?;
                for (c, v) in row.iter().enumerate() {
                    m[r][c] = v
                        .as_f64()
                        .ok_or_else(|| bad(format!("frame {i}: row {r} is not 4 numbers")))?;
                }
            }
            let col = |c: usize| DVec4::new(m[0][c], m[1][c], m[2][c], m[3][c]);
            let mat = DMat4::from_cols(col(0), col(1), col(2), col(3));
            if (mat.row(3) - DVec4::W).length() > 1e-9 {
                return Err(bad(format!(
                    "frame {i}: last row of 'transform_matrix' is not 0 0 0 1"
                )));
            }
            frames.push(NerfstudioFrame {
                file_path,
                pose: opengl_to_opencv(&mat),
            });
        }
        Ok(Self {
            camera,
            frames,
            ply_file_path: doc
                .get("ply_file_path")
                .and_then(Value::as_str)
                .map(str::to_string),
        })
    }
}
