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
    /// The frame's own intrinsics, where they differ from the shared ones.
    pub camera: Option<Camera>,
}

impl NerfstudioFrame {
    /// This frame's camera: its own, or the file's shared one.
    pub fn camera_or<'a>(&'a self, shared: &'a Camera) -> &'a Camera {
        self.camera.as_ref().unwrap_or(shared)
    }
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
        let frames: Vec<Value> = self
            .frames
            .iter()
            .map(|f| {
                let m = opencv_to_opengl(&f.pose);
                let rows: Vec<[f64; 4]> = (0..4).map(|r| m.row(r).to_array()).collect();
                let mut frame = json!({ "file_path": f.file_path, "transform_matrix": rows });
                if let Some(c) = &f.camera {
                    for (k, v) in camera_json(c).as_object().into_iter().flatten() {
                        frame[k] = v.clone();
                    }
                }
                frame
            })
            .collect();
        let mut doc = camera_json(c);
        doc["camera_model"] = json!("OPENCV");
        doc["frames"] = json!(frames);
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

    /// Reads a file as nerfstudio, instant-ngp and the NeRF-synthetic
    /// (Blender) sets write them: intrinsics at the top level, per frame, or
    /// both (a frame's own override the shared ones); `fl_x`/`fl_y` or
    /// `camera_angle_x`/`camera_angle_y`; `w`/`h` or, when absent, the first
    /// image's size; the principal point at the centre when absent; a
    /// `file_path` without an extension (Blender's `./train/r_0`) resolved
    /// to the `.png`/`.jpg` beside it. A `camera_model` other than a pinhole
    /// or OpenCV's is refused by name, as are a camera [`Camera::validate`]
    /// refuses and a rotation that is not orthonormal.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let doc: Value = serde_json::from_str(&read_text(path)?)
            .map_err(|e| FileError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
        let bad = |msg: String| FileError::invalid(path, msg);
        let dir = path.parent().unwrap_or(Path::new("."));
        match doc.get("camera_model").and_then(Value::as_str) {
            None | Some("OPENCV" | "PINHOLE" | "SIMPLE_PINHOLE") => {}
            Some(other) => {
                return Err(bad(format!(
                    "camera_model {other} is not supported (OPENCV, PINHOLE and \
                     SIMPLE_PINHOLE are): undistort the images first, e.g. with COLMAP's \
                     image_undistorter"
                )))
            }
        }
        let list = doc
            .get("frames")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("missing 'frames' array".into()))?;
        let first_image = list
            .first()
            .and_then(|f| f.get("file_path"))
            .and_then(Value::as_str)
            .map(|p| resolve(dir, p));
        let shared = intrinsics(&doc, None, || {
            first_image.as_deref().and_then(|p| image_size(dir, p))
        })
        .map_err(bad)?;
        let mut frames = Vec::new();
        for (i, f) in list.iter().enumerate() {
            let file_path = resolve(
                dir,
                f.get("file_path")
                    .and_then(Value::as_str)
                    .ok_or_else(|| bad(format!("frame {i}: missing 'file_path'")))?,
            );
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
            let camera = intrinsics(f, shared.as_ref(), || image_size(dir, &file_path))
                .map_err(|e| bad(format!("frame {i}: {e}")))?;
            let r = opengl_to_opencv(&mat).rotation;
            let gram = r.transpose() * r - DMat3::IDENTITY;
            let off = gram
                .to_cols_array()
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            if off > 1e-3 || r.determinant() < 0.0 {
                return Err(bad(format!(
                    "frame {i}: the rotation of 'transform_matrix' is not orthonormal (scaled, \
                     sheared or mirrored by {off:.2e}): write a rigid camera-to-world matrix"
                )));
            }
            frames.push(NerfstudioFrame {
                file_path,
                pose: opengl_to_opencv(&mat),
                camera: camera.filter(|c| Some(*c) != shared),
            });
        }
        let camera =
            shared
                .or_else(|| frames.first().and_then(|f: &NerfstudioFrame| f.camera))
                .ok_or_else(|| {
                    bad("no intrinsics: give 'fl_x' (pixels) or 'camera_angle_x' (radians), at the \
                     top level or per frame"
                    .into())
                })?;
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

/// A frame's image path as given, or for one without an extension that does
/// not exist (Blender's `./train/r_0`) the `.png`, `.jpg` or `.jpeg` beside it.
fn resolve(dir: &Path, rel: &str) -> String {
    if dir.join(rel).exists() || Path::new(rel).extension().is_some() {
        return rel.to_string();
    }
    ["png", "jpg", "jpeg"]
        .iter()
        .map(|e| format!("{rel}.{e}"))
        .find(|p| dir.join(p).is_file())
        .unwrap_or_else(|| rel.to_string())
}

/// An image's size from its header.
fn image_size(dir: &Path, rel: &str) -> Option<(u32, u32)> {
    image::image_dimensions(dir.join(rel)).ok()
}

/// The intrinsics `obj` (the top level, or a frame) gives over `fallback`:
/// `None` when it names none and there is no fallback.
fn intrinsics(
    obj: &Value,
    fallback: Option<&Camera>,
    size: impl Fn() -> Option<(u32, u32)>,
) -> Result<Option<Camera>, String> {
    let num = |k: &str| obj.get(k).and_then(Value::as_f64);
    let keys = [
        "fl_x",
        "fl_y",
        "camera_angle_x",
        "camera_angle_y",
        "w",
        "h",
        "cx",
        "cy",
        "k1",
        "k2",
        "k3",
        "p1",
        "p2",
    ];
    if keys.iter().all(|k| num(k).is_none()) {
        return Ok(fallback.copied());
    }
    let (w, h) = match (num("w"), num("h")) {
        (Some(w), Some(h)) if w >= 1.0 && h >= 1.0 => (w as u32, h as u32),
        (Some(_), Some(_)) => return Err("'w' and 'h' must be at least 1".into()),
        _ => fallback
            .map(|c| (c.width, c.height))
            .or_else(&size)
            .ok_or("no 'w' and 'h', and the first image's size could not be read")?,
    };
    let from_angle = |a: f64, side: u32| 0.5 * side as f64 / (0.5 * a).tan();
    let own_fx = num("fl_x").or_else(|| num("camera_angle_x").map(|a| from_angle(a, w)));
    let own_fy = num("fl_y").or_else(|| num("camera_angle_y").map(|a| from_angle(a, h)));
    // Square pixels where only one focal length is given.
    let fx = own_fx
        .or(own_fy)
        .or(fallback.map(|c| c.fx))
        .ok_or("no focal length: give 'fl_x' (pixels) or 'camera_angle_x' (radians)")?;
    let fy = own_fy.or(own_fx).or(fallback.map(|c| c.fy)).unwrap_or(fx);
    let centre = |k: &str, side: u32, old: Option<f64>| {
        num(k)
            .map(|c| c - PIXEL_CENTRE)
            .or(old)
            .unwrap_or(0.5 * side as f64 - PIXEL_CENTRE)
    };
    let distortion = if ["k1", "k2", "k3", "p1", "p2"]
        .iter()
        .any(|k| num(k).is_some())
    {
        let d = |k: &str| num(k).unwrap_or(0.0);
        Distortion {
            k1: d("k1"),
            k2: d("k2"),
            p1: d("p1"),
            p2: d("p2"),
            k3: d("k3"),
        }
    } else {
        fallback.map(|c| c.distortion).unwrap_or_default()
    };
    let camera = Camera {
        width: w,
        height: h,
        fx,
        fy,
        cx: centre("cx", w, fallback.map(|c| c.cx)),
        cy: centre("cy", h, fallback.map(|c| c.cy)),
        distortion,
    };
    camera.validate()?;
    Ok(Some(camera))
}

/// A camera's fields as nerfstudio names them.
fn camera_json(c: &Camera) -> Value {
    let d = c.distortion;
    json!({
        "fl_x": c.fx, "fl_y": c.fy, "cx": c.cx + PIXEL_CENTRE, "cy": c.cy + PIXEL_CENTRE,
        "w": c.width, "h": c.height,
        "k1": d.k1, "k2": d.k2, "k3": d.k3, "p1": d.p1, "p2": d.p2,
    })
}
