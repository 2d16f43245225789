//! COLMAP's binary model (`cameras.bin`, `images.bin`, `points3D.bin`), as
//! COLMAP's `ReadCamerasBinary` / `ReadImagesBinary` / `ReadPoints3DBinary`
//! lay it out: little-endian, a `u64` count, then per record its fields in
//! order, with no padding. `rigs.bin` and `frames.bin` (COLMAP 3.12 and later)
//! are not read: every image here is its own frame of a one-camera rig.
//!
//! Every count is checked against the bytes left before anything is
//! allocated, so a cut or corrupt file is an error that names the file and
//! the record, never a huge allocation or a panic.

use std::path::Path;

use glam::{DQuat, DVec3};

use super::{camera_to_world, colmap_camera, ColmapImage, ColmapModel, ColmapPoint};
use crate::fileio::FileError;

/// COLMAP's camera model ids (`colmap/sensor/models.h`), for naming the
/// refused ones; the supported ones are read by name in [`colmap_camera`].
const MODEL_NAMES: [&str; 18] = [
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "OPENCV",
    "OPENCV_FISHEYE",
    "FULL_OPENCV",
    "FOV",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
    "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE",
    "SIMPLE_DIVISION",
    "DIVISION",
    "SIMPLE_FISHEYE",
    "FISHEYE",
    "EUCM",
    "EQUIRECTANGULAR",
];

/// Parameter counts of the supported models, by id; the others' counts are
/// never needed, as their first camera ends the read.
fn param_count(model: i32) -> Option<usize> {
    match model {
        0 => Some(3),
        1 | 2 => Some(4),
        3 => Some(5),
        4 => Some(8),
        6 => Some(12),
        _ => None,
    }
}

/// Reads the three binary files in `dir`.
pub(super) fn read(dir: &Path) -> Result<ColmapModel, FileError> {
    Ok(ColmapModel {
        cameras: read_cameras(&dir.join("cameras.bin"))?,
        images: read_images(&dir.join("images.bin"))?,
        points: read_points(&dir.join("points3D.bin"))?,
    })
}

/// A cursor over one file's bytes whose errors name the file and what was
/// being read.
struct Reader<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &dyn Fn() -> String) -> Result<&'a [u8], FileError> {
        if self.bytes.len() - self.at < n {
            return Err(FileError::invalid(
                self.path,
                format!(
                    "the file ends inside {} (byte {} of {}): it is cut short or not a COLMAP \
                     binary model; re-export it with COLMAP's model_converter",
                    what(),
                    self.at,
                    self.bytes.len()
                ),
            ));
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &dyn Fn() -> String) -> Result<[u8; N], FileError> {
        Ok(self
            .take(N, what)?
            .try_into()
            .expect("take returns N bytes"))
    }

    fn u32(&mut self, what: &dyn Fn() -> String) -> Result<u32, FileError> {
        self.array(what).map(u32::from_le_bytes)
    }

    fn i32(&mut self, what: &dyn Fn() -> String) -> Result<i32, FileError> {
        self.array(what).map(i32::from_le_bytes)
    }

    fn u64(&mut self, what: &dyn Fn() -> String) -> Result<u64, FileError> {
        self.array(what).map(u64::from_le_bytes)
    }

    fn f64s<const N: usize>(&mut self, what: &dyn Fn() -> String) -> Result<[f64; N], FileError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = f64::from_le_bytes(self.array(what)?);
        }
        Ok(out)
    }

    /// A record count whose records take at least `min_bytes` each: refused
    /// when the file cannot hold that many, before anything is allocated.
    fn count(&mut self, min_bytes: usize, what: &dyn Fn() -> String) -> Result<usize, FileError> {
        let n = self.u64(what)?;
        let left = (self.bytes.len() - self.at) as u64;
        if n.checked_mul(min_bytes as u64)
            .is_none_or(|need| need > left)
        {
            return Err(FileError::invalid(
                self.path,
                format!(
                    "{} gives {n} records, more than its {left} remaining bytes hold: the file is \
                     cut short or corrupt",
                    what()
                ),
            ));
        }
        Ok(n as usize)
    }

    /// Refuses bytes after the last record (a file of another format whose
    /// prefix happened to parse).
    fn finish(&self) -> Result<(), FileError> {
        if self.at != self.bytes.len() {
            return Err(FileError::invalid(
                self.path,
                format!(
                    "{} bytes follow the last record: not a COLMAP binary model",
                    self.bytes.len() - self.at
                ),
            ));
        }
        Ok(())
    }
}

fn open<T>(
    path: &Path,
    body: impl FnOnce(&mut Reader) -> Result<T, FileError>,
) -> Result<T, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    let mut r = Reader {
        path,
        bytes: &bytes,
        at: 0,
    };
    let out = body(&mut r)?;
    r.finish()?;
    Ok(out)
}

fn read_cameras(path: &Path) -> Result<Vec<(u32, crate::geometry::Camera)>, FileError> {
    open(path, |r| {
        // id, model, width, height, then at least 3 parameters.
        let n = r.count(4 + 4 + 8 + 8 + 3 * 8, &|| "the camera count".into())?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let what = || format!("camera {} of {n}", i + 1);
            let id = r.u32(&what)?;
            let model = r.i32(&what)?;
            let name = usize::try_from(model)
                .ok()
                .and_then(|m| MODEL_NAMES.get(m))
                .copied();
            let Some(count) = param_count(model) else {
                let named = name.map_or(format!("model id {model}"), str::to_string);
                return Err(FileError::invalid(
                    path,
                    format!(
                        "camera {id}: camera model {named} is not supported (this reader knows \
                         SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV; \
                         undistort the images with COLMAP's image_undistorter for the others)"
                    ),
                ));
            };
            let size = |v: u64, side: &str| {
                u32::try_from(v).map_err(|_| {
                    FileError::invalid(
                        path,
                        format!("camera {id}: {side} {v} is not an image size"),
                    )
                })
            };
            let width = size(r.u64(&what)?, "width")?;
            let height = size(r.u64(&what)?, "height")?;
            let mut params = vec![0.0; count];
            for p in &mut params {
                *p = r.f64s::<1>(&what)?[0];
            }
            let camera = colmap_camera(
                name.expect("supported ids are named"),
                width,
                height,
                &params,
            )
            .map_err(|e| FileError::invalid(path, format!("camera {id}: {e}")))?;
            out.push((id, camera));
        }
        Ok(out)
    })
}

fn read_images(path: &Path) -> Result<Vec<ColmapImage>, FileError> {
    open(path, |r| {
        // id, pose, camera id, an empty name's NUL, the keypoint count.
        let n = r.count(4 + 7 * 8 + 4 + 1 + 8, &|| "the image count".into())?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let what = || format!("image {} of {n}", i + 1);
            let id = r.u32(&what)?;
            let [qw, qx, qy, qz, tx, ty, tz] = r.f64s(&what)?;
            let camera_id = r.u32(&what)?;
            let rest = &r.bytes[r.at..];
            let len = rest.iter().position(|&b| b == 0).ok_or_else(|| {
                FileError::invalid(path, format!("image {id}: its name has no terminating NUL"))
            })?;
            let name = std::str::from_utf8(r.take(len, &what)?)
                .map_err(|_| {
                    FileError::invalid(path, format!("image {id}: its name is not UTF-8"))
                })?
                .to_string();
            r.take(1, &what)?;
            let q = DQuat::from_xyzw(qx, qy, qz, qw);
            let finite = [qw, qx, qy, qz, tx, ty, tz].iter().all(|v| v.is_finite());
            if !finite || q.length() < 1e-9 {
                return Err(FileError::invalid(
                    path,
                    format!("image {id} ({name}): its pose is not a rotation and a translation"),
                ));
            }
            let k = r.count(3 * 8, &|| format!("image {id}'s keypoint count"))?;
            let mut points2d = Vec::with_capacity(k);
            for _ in 0..k {
                let [x, y] = r.f64s(&what)?;
                // COLMAP writes an unset 3D point as u64::MAX, which is -1
                // as the text format writes it.
                points2d.push((x, y, r.u64(&what)? as i64));
            }
            out.push(ColmapImage {
                id,
                camera_id,
                name,
                pose: camera_to_world(q, DVec3::new(tx, ty, tz)),
                points2d,
            });
        }
        Ok(out)
    })
}

fn read_points(path: &Path) -> Result<Vec<ColmapPoint>, FileError> {
    open(path, |r| {
        // id, position, colour, error, track length.
        let n = r.count(8 + 3 * 8 + 3 + 8 + 8, &|| "the point count".into())?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let what = || format!("point {} of {n}", i + 1);
            let id = r.u64(&what)?;
            let [x, y, z] = r.f64s(&what)?;
            let color = r.array::<3>(&what)?;
            let [error] = r.f64s(&what)?;
            let t = r.count(8, &|| format!("point {id}'s track length"))?;
            let mut track = Vec::with_capacity(t);
            for _ in 0..t {
                track.push((r.u32(&what)?, r.u32(&what)?));
            }
            out.push(ColmapPoint {
                id,
                position: DVec3::new(x, y, z),
                color,
                error,
                track,
            });
        }
        Ok(out)
    })
}
