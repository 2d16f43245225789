//! KITTI odometry sequences: `sequences/NN/image_0|image_2/*.png`,
//! `sequences/NN/calib.txt` (P0..P3), optional `times.txt`, and
//! `poses/NN.txt` where the sequence has ground truth.

use std::path::{Path, PathBuf};

use crate::fileio::{data_lines, parse_numbers, read_text, FileError};
use crate::geometry::camera::{Camera, Distortion};
use crate::geometry::Trajectory;

/// Which rectified stereo pair to read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KittiCamera {
    /// Greyscale pair: `image_0` (left, P0) and P1.
    Gray,
    /// Colour pair: `image_2` (left, P2) and P3.
    Color,
}

impl KittiCamera {
    /// (left, right) projection indices.
    fn pair(self) -> (usize, usize) {
        match self {
            KittiCamera::Gray => (0, 1),
            KittiCamera::Color => (2, 3),
        }
    }
}

/// The four rectified projection matrices of `calib.txt`, row-major 3x4.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KittiCalibration {
    /// P0..P3.
    pub projections: [[f64; 12]; 4],
}

impl KittiCalibration {
    /// Parses `calib.txt`: lines `Pi: 12 numbers`; other keys (`Tr`) are ignored.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let text = read_text(path)?;
        let mut found: [Option<[f64; 12]>; 4] = [None; 4];
        for (line, l) in data_lines(&text) {
            let (key, values) = l.split_once(':').ok_or_else(|| {
                FileError::parse(path, line, "expected 'KEY: values' (e.g. 'P0: 12 numbers')")
            })?;
            let index = match key.trim() {
                "P0" => 0,
                "P1" => 1,
                "P2" => 2,
                "P3" => 3,
                _ => continue,
            };
            let v = parse_numbers(path, line, values)?;
            let p: [f64; 12] = v.as_slice().try_into().map_err(|_| {
                FileError::parse(
                    path,
                    line,
                    format!("{key} has {} numbers (a 3x4 projection needs 12)", v.len()),
                )
            })?;
            if p[0] <= 0.0 || p[5] <= 0.0 {
                return Err(FileError::parse(
                    path,
                    line,
                    format!("{key} has a non-positive focal length"),
                ));
            }
            found[index] = Some(p);
        }
        let mut projections = [[0.0; 12]; 4];
        for (i, p) in found.iter().enumerate() {
            projections[i] = p.ok_or_else(|| FileError::invalid(path, format!("no P{i} line")))?;
        }
        Ok(Self { projections })
    }

    /// Intrinsics of camera `index` (0..4) for `width x height` images.
    pub fn camera(&self, index: usize, width: u32, height: u32) -> Camera {
        let p = &self.projections[index];
        Camera {
            width,
            height,
            fx: p[0],
            fy: p[5],
            cx: p[2],
            cy: p[6],
            distortion: Distortion::default(),
        }
    }

    /// Stereo baseline (metres) of a pair: the difference of the cameras'
    /// x offsets `-P[0,3] / P[0,0]`.
    pub fn baseline(&self, pair: KittiCamera) -> f64 {
        let (l, r) = pair.pair();
        let offset = |i: usize| -self.projections[i][3] / self.projections[i][0];
        offset(r) - offset(l)
    }
}

/// One KITTI odometry sequence, left camera of a pair.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiSequence {
    /// `sequences/NN`.
    pub dir: PathBuf,
    /// Left-camera intrinsics (rectified, no distortion).
    pub camera: Camera,
    /// Stereo baseline of the pair, metres.
    pub baseline: f64,
    /// Left images in order.
    pub images: Vec<PathBuf>,
    /// `times.txt`, one timestamp per image, if present.
    pub times: Option<Vec<f64>>,
    /// `poses/NN.txt` (timestamps from `times.txt` when present), if present.
    pub poses: Option<Trajectory>,
}

/// Reads a sequence's `times.txt`: one timestamp (seconds) per line.
pub fn read_times(path: &Path) -> Result<Vec<f64>, FileError> {
    let text = read_text(path)?;
    let mut t = Vec::new();
    for (line, l) in data_lines(&text) {
        let v = parse_numbers(path, line, l)?;
        if v.len() != 1 {
            return Err(FileError::parse(
                path,
                line,
                format!("{} fields (expected one timestamp)", v.len()),
            ));
        }
        t.push(v[0]);
    }
    Ok(t)
}

impl KittiSequence {
    /// Opens sequence `sequence` (e.g. `"00"`) of the dataset at `root`.
    pub fn open(
        root: impl AsRef<Path>,
        sequence: &str,
        pair: KittiCamera,
    ) -> Result<Self, FileError> {
        let root = root.as_ref();
        let dir = root.join("sequences").join(sequence);
        let image_dir = dir.join(match pair {
            KittiCamera::Gray => "image_0",
            KittiCamera::Color => "image_2",
        });
        let mut images: Vec<PathBuf> = std::fs::read_dir(&image_dir)
            .map_err(|e| FileError::io(&image_dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        images.sort();
        let first = images
            .first()
            .ok_or_else(|| FileError::invalid(&image_dir, "no .png images"))?;
        let (width, height) = image::image_dimensions(first)
            .map_err(|e| FileError::invalid(first, format!("cannot read image size: {e}")))?;
        let calib = KittiCalibration::read(&dir.join("calib.txt"))?;
        let times_path = dir.join("times.txt");
        let times = if times_path.exists() {
            let t = read_times(&times_path)?;
            if t.len() != images.len() {
                return Err(FileError::invalid(
                    &times_path,
                    format!("{} timestamps for {} images", t.len(), images.len()),
                ));
            }
            Some(t)
        } else {
            None
        };
        let poses_path = root.join("poses").join(format!("{sequence}.txt"));
        let poses = if poses_path.exists() {
            let mut p = Trajectory::read_kitti(&poses_path)?;
            if p.len() != images.len() {
                return Err(FileError::invalid(
                    &poses_path,
                    format!("{} poses for {} images", p.len(), images.len()),
                ));
            }
            if let Some(t) = &times {
                p.timestamps = t.clone();
            }
            Some(p)
        } else {
            None
        };
        Ok(Self {
            camera: calib.camera(pair.pair().0, width, height),
            baseline: calib.baseline(pair),
            dir,
            images,
            times,
            poses,
        })
    }
}
