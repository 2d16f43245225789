//! COLMAP's sparse model as COLMAP, brush and nerfstudio read it: the text
//! files (`cameras.txt`, `images.txt`, `points3D.txt`), which `run` writes,
//! and the binary ones (`cameras.bin`, …, `binary`), which COLMAP's GUI and
//! mapper write by default. Poses are world-to-camera (`qw qx qy qz tx ty
//! tz`), OpenCV camera axes.

mod binary;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};

use crate::fileio::{data_lines, parse_numbers, read_text, write_atomically, FileError};
use crate::geometry::camera::{Camera, Distortion};
use crate::geometry::Pose;

/// One registered image.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    /// Image id (1-based in COLMAP's own output).
    pub id: u32,
    /// Id of its camera in [`ColmapModel::cameras`].
    pub camera_id: u32,
    /// File name relative to the image folder.
    pub name: String,
    /// Camera-to-world pose (written inverted, as COLMAP stores it).
    pub pose: Pose,
    /// Keypoints `(x, y, point3D id or -1)`; may be empty.
    pub points2d: Vec<(f64, f64, i64)>,
}

/// One 3D point.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapPoint {
    /// Point id.
    pub id: u64,
    /// Position in the world.
    pub position: DVec3,
    /// Colour.
    pub color: [u8; 3],
    /// Mean reprojection error, pixels.
    pub error: f64,
    /// Observations `(image id, index into that image's points2d)`; may be empty.
    pub track: Vec<(u32, u32)>,
}

/// A COLMAP sparse model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    /// `(camera id, camera)`: written as PINHOLE without distortion, OPENCV
    /// with k1 k2 p1 p2, FULL_OPENCV when k3 is non-zero.
    pub cameras: Vec<(u32, Camera)>,
    /// Registered images.
    pub images: Vec<ColmapImage>,
    /// Sparse points.
    pub points: Vec<ColmapPoint>,
}

/// COLMAP puts the top-left pixel's centre at (0.5, 0.5), this crate's
/// cameras (OpenCV's convention) at (0, 0): the principal point moves by
/// half a pixel on export and import.
const PIXEL_CENTRE: f64 = 0.5;

fn camera_line(id: u32, c: &Camera) -> String {
    let d = c.distortion;
    let c = &Camera {
        cx: c.cx + PIXEL_CENTRE,
        cy: c.cy + PIXEL_CENTRE,
        ..*c
    };
    let (model, params) = if d.is_none() {
        ("PINHOLE", vec![c.fx, c.fy, c.cx, c.cy])
    } else if d.k3 == 0.0 {
        (
            "OPENCV",
            vec![c.fx, c.fy, c.cx, c.cy, d.k1, d.k2, d.p1, d.p2],
        )
    } else {
        (
            "FULL_OPENCV",
            vec![
                c.fx, c.fy, c.cx, c.cy, d.k1, d.k2, d.p1, d.p2, d.k3, 0.0, 0.0, 0.0,
            ],
        )
    };
    let params: Vec<String> = params.iter().map(f64::to_string).collect();
    format!(
        "{id} {model} {} {} {}\n",
        c.width,
        c.height,
        params.join(" ")
    )
}

/// World-to-camera quaternion (w, x, y, z) and translation of a camera-to-world pose.
pub fn world_to_camera(pose: &Pose) -> (DQuat, DVec3) {
    let r = pose.rotation.transpose();
    let q = DQuat::from_mat3(&r).normalize();
    // COLMAP writes qw >= 0; q and -q are the same rotation.
    let q = if q.w < 0.0 { -q } else { q };
    (q, -(r * pose.translation))
}

/// The camera-to-world pose of a world-to-camera quaternion and translation.
pub fn camera_to_world(q: DQuat, t: DVec3) -> Pose {
    let r = DMat3::from_quat(q.normalize()).transpose();
    Pose {
        rotation: r,
        translation: -(r * t),
    }
}

impl ColmapModel {
    /// `cameras.txt`.
    pub fn cameras_txt(&self) -> String {
        let mut s = format!(
            "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: {}\n",
            self.cameras.len()
        );
        for (id, c) in &self.cameras {
            s.push_str(&camera_line(*id, c));
        }
        s
    }

    /// `images.txt`: two lines per image, the second (keypoints) possibly empty.
    pub fn images_txt(&self) -> String {
        let observations: usize = self.images.iter().map(|i| i.points2d.len()).sum();
        let mean = if self.images.is_empty() {
            0.0
        } else {
            observations as f64 / self.images.len() as f64
        };
        let mut s = format!(
            "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: {}, mean observations per image: {mean}\n",
            self.images.len()
        );
        for im in &self.images {
            let (q, t) = world_to_camera(&im.pose);
            let _ = writeln!(
                s,
                "{} {} {} {} {} {} {} {} {} {}",
                im.id, q.w, q.x, q.y, q.z, t.x, t.y, t.z, im.camera_id, im.name
            );
            let pts: Vec<String> = im
                .points2d
                .iter()
                .map(|(x, y, id)| format!("{x} {y} {id}"))
                .collect();
            s.push_str(&pts.join(" "));
            s.push('\n');
        }
        s
    }

    /// `points3D.txt`.
    pub fn points3d_txt(&self) -> String {
        let tracks: usize = self.points.iter().map(|p| p.track.len()).sum();
        let mean = if self.points.is_empty() {
            0.0
        } else {
            tracks as f64 / self.points.len() as f64
        };
        let mut s = format!(
            "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n# Number of points: {}, mean track length: {mean}\n",
            self.points.len()
        );
        for p in &self.points {
            let v = p.position;
            let _ = write!(
                s,
                "{} {} {} {} {} {} {} {}",
                p.id, v.x, v.y, v.z, p.color[0], p.color[1], p.color[2], p.error
            );
            for (image, idx) in &p.track {
                let _ = write!(s, " {image} {idx}");
            }
            s.push('\n');
        }
        s
    }

    /// Writes the three files into `dir` (created if missing), each atomically.
    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        std::fs::create_dir_all(dir).map_err(|e| FileError::io(dir, e))?;
        write_atomically(&dir.join("cameras.txt"), self.cameras_txt().as_bytes())?;
        write_atomically(&dir.join("images.txt"), self.images_txt().as_bytes())?;
        write_atomically(&dir.join("points3D.txt"), self.points3d_txt().as_bytes())
    }

    /// Reads the model in `dir`: the binary files when all three are there,
    /// else the text ones (COLMAP's own order). Camera models other than
    /// SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and
    /// FULL_OPENCV (without k4..k6) are refused by name.
    pub fn read(dir: &Path) -> Result<Self, FileError> {
        match ModelFormat::of(dir) {
            Some(ModelFormat::Binary) => binary::read(dir),
            Some(ModelFormat::Text) | None => Ok(Self {
                cameras: read_cameras(&dir.join("cameras.txt"))?,
                images: read_images(&dir.join("images.txt"))?,
                points: read_points(&dir.join("points3D.txt"))?,
            }),
        }
    }

    /// The camera of `image`, read from the model in `dir`; an id that the
    /// cameras file lacks is an error naming both files.
    pub fn camera_of(&self, image: &ColmapImage, dir: &Path) -> Result<Camera, FileError> {
        self.cameras
            .iter()
            .find(|(id, _)| *id == image.camera_id)
            .map(|(_, c)| *c)
            .ok_or_else(|| {
                FileError::invalid(
                    &Self::file(dir, "images"),
                    format!(
                        "image {} names camera {}, which {} lacks",
                        image.name,
                        image.camera_id,
                        Self::file(dir, "cameras").display()
                    ),
                )
            })
    }

    /// The folder of the model `input` names: `input` itself, or COLMAP's
    /// `sparse/0` or `sparse` under it; `None` when none holds a model.
    pub fn find(input: &Path) -> Option<PathBuf> {
        [
            input.to_path_buf(),
            input.join("sparse/0"),
            input.join("sparse"),
        ]
        .into_iter()
        .find(|dir| ModelFormat::of(dir).is_some())
    }

    /// The file of the model in `dir` that holds `what` (`"cameras"`,
    /// `"images"` or `"points3D"`), as [`ColmapModel::read`] reads it: for
    /// naming it in messages.
    pub fn file(dir: &Path, what: &str) -> PathBuf {
        let ext = match ModelFormat::of(dir) {
            Some(ModelFormat::Binary) => "bin",
            _ => "txt",
        };
        dir.join(format!("{what}.{ext}"))
    }
}

/// How a model folder stores its model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ModelFormat {
    Text,
    Binary,
}

impl ModelFormat {
    /// COLMAP's `Reconstruction::Read`: binary when the three `.bin` files
    /// exist, else text. A folder with only some of either's files is still
    /// taken as that model, so that reading it names the missing file.
    fn of(dir: &Path) -> Option<Self> {
        let has = |f: &str| dir.join(f).is_file();
        if ["cameras.bin", "images.bin", "points3D.bin"]
            .iter()
            .all(|f| has(f))
        {
            Some(Self::Binary)
        } else if has("images.txt") || has("cameras.txt") {
            Some(Self::Text)
        } else if has("images.bin") || has("cameras.bin") {
            Some(Self::Binary)
        } else {
            None
        }
    }
}

fn int<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    field: &str,
    what: &str,
) -> Result<T, FileError> {
    field.parse().map_err(|_| {
        FileError::parse(
            path,
            line,
            format!("{what} '{field}' is not a valid integer"),
        )
    })
}

/// The camera of a COLMAP camera model `model` of `width` x `height` with
/// `params` in COLMAP's order (f, cx, cy[, k[, k2]] for the simple models;
/// fx, fy, cx, cy, k1, k2, p1, p2[, k3..k6] for OpenCV's), principal point
/// moved to this crate's pixel-centre convention.
fn colmap_camera(model: &str, width: u32, height: u32, p: &[f64]) -> Result<Camera, String> {
    let want = match model {
        "SIMPLE_PINHOLE" => 3,
        "PINHOLE" => 4,
        "SIMPLE_RADIAL" => 4,
        "RADIAL" => 5,
        "OPENCV" => 8,
        "FULL_OPENCV" => 12,
        other => {
            return Err(format!(
                "camera model {other} is not supported (this reader knows SIMPLE_PINHOLE, \
                 PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV; undistort the images \
                 with COLMAP's image_undistorter for the others)"
            ))
        }
    };
    if p.len() != want {
        return Err(format!(
            "{model} takes {want} parameters, found {}",
            p.len()
        ));
    }
    if want == 12 && p[9..].iter().any(|&k| k != 0.0) {
        return Err("FULL_OPENCV with k4..k6 is not representable (rational model)".into());
    }
    let (fx, fy, cx, cy, distortion) = match model {
        "SIMPLE_PINHOLE" | "SIMPLE_RADIAL" | "RADIAL" => (
            p[0],
            p[0],
            p[1],
            p[2],
            Distortion::from_coefficients(&[
                p.get(3).copied().unwrap_or(0.0),
                p.get(4).copied().unwrap_or(0.0),
            ]),
        ),
        _ => (
            p[0],
            p[1],
            p[2],
            p[3],
            Distortion::from_coefficients(&p[4..]),
        ),
    };
    let camera = Camera {
        width,
        height,
        fx,
        fy,
        cx: cx - PIXEL_CENTRE,
        cy: cy - PIXEL_CENTRE,
        distortion,
    };
    camera.validate()?;
    Ok(camera)
}

fn read_cameras(path: &Path) -> Result<Vec<(u32, Camera)>, FileError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (line, l) in data_lines(&text) {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 4 {
            return Err(FileError::parse(
                path,
                line,
                "expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]'",
            ));
        }
        let id = int(path, line, f[0], "camera id")?;
        let (width, height) = (
            int(path, line, f[2], "width")?,
            int(path, line, f[3], "height")?,
        );
        let p = parse_numbers(path, line, &f[4..].join(" "))?;
        let camera = colmap_camera(f[1], width, height, &p)
            .map_err(|e| FileError::parse(path, line, format!("camera {id}: {e}")))?;
        out.push((id, camera));
    }
    Ok(out)
}

fn read_images(path: &Path) -> Result<Vec<ColmapImage>, FileError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate();
    while let Some((i, raw)) = lines.next() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let line = i + 1;
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 10 {
            return Err(FileError::parse(
                path,
                line,
                "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'",
            ));
        }
        let v = parse_numbers(path, line, &f[1..8].join(" "))?;
        let q = DQuat::from_xyzw(v[1], v[2], v[3], v[0]);
        if q.length() < 1e-9 {
            return Err(FileError::parse(path, line, "zero quaternion"));
        }
        // The keypoint line always follows, even when empty.
        let (pi, pts) = lines
            .next()
            .map(|(j, l)| (j + 1, l.trim()))
            .unwrap_or((line + 1, ""));
        let nums: Vec<&str> = pts.split_whitespace().collect();
        if nums.len() % 3 != 0 {
            return Err(FileError::parse(
                path,
                pi,
                "keypoints must be 'X Y POINT3D_ID' triples",
            ));
        }
        let mut points2d = Vec::new();
        for c in nums.chunks(3) {
            let xy = parse_numbers(path, pi, &c[..2].join(" "))?;
            points2d.push((xy[0], xy[1], int(path, pi, c[2], "point3D id")?));
        }
        out.push(ColmapImage {
            id: int(path, line, f[0], "image id")?,
            camera_id: int(path, line, f[8], "camera id")?,
            name: f[9..].join(" "),
            pose: camera_to_world(q, DVec3::new(v[4], v[5], v[6])),
            points2d,
        });
    }
    Ok(out)
}

fn read_points(path: &Path) -> Result<Vec<ColmapPoint>, FileError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (line, l) in data_lines(&text) {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 8 || (f.len() - 8) % 2 != 0 {
            return Err(FileError::parse(
                path,
                line,
                "expected 'POINT3D_ID X Y Z R G B ERROR [IMAGE_ID POINT2D_IDX]...'",
            ));
        }
        let xyz = parse_numbers(path, line, &f[1..4].join(" "))?;
        let mut color = [0u8; 3];
        for (c, s) in color.iter_mut().zip(&f[4..7]) {
            *c = int(path, line, s, "colour")?;
        }
        let track = f[8..]
            .chunks(2)
            .map(|c| {
                Ok((
                    int(path, line, c[0], "image id")?,
                    int(path, line, c[1], "point2D index")?,
                ))
            })
            .collect::<Result<_, FileError>>()?;
        out.push(ColmapPoint {
            id: int(path, line, f[0], "point id")?,
            position: DVec3::new(xyz[0], xyz[1], xyz[2]),
            color,
            error: parse_numbers(path, line, f[7])?[0],
            track,
        });
    }
    Ok(out)
}
