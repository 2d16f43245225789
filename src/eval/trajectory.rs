//! Timestamped camera-to-world poses and the TUM trajectory format
//! (`timestamp tx ty tz qx qy qz qw`, one pose per line, `#` comments).

use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use thiserror::Error;

/// A rigid camera-to-world pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation (camera to world).
    pub rotation: DMat3,
    /// Camera centre in the world.
    pub translation: DVec3,
}

impl Pose {
    /// A camera at `eye` looking at `target` (OpenCV axes: x right, y down,
    /// z forward), with image "up" (−y) towards `up`.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> Pose {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        Pose {
            rotation: DMat3::from_cols(x, z.cross(x), z),
            translation: eye,
        }
    }

    /// `self⁻¹ · other`: `other` expressed in `self`'s frame.
    pub fn relative_to(&self, other: &Pose) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt * other.rotation,
            translation: rt * (other.translation - self.translation),
        }
    }

    /// Rotation angle in degrees (0..=180), from sin and cos together so
    /// small angles keep full precision (acos of the trace alone does not).
    pub fn angle_deg(&self) -> f64 {
        let r = &self.rotation;
        let axis = DVec3::new(
            r.y_axis.z - r.z_axis.y,
            r.z_axis.x - r.x_axis.z,
            r.x_axis.y - r.y_axis.x,
        );
        let cos = 0.5 * (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0);
        (0.5 * axis.length()).atan2(cos).to_degrees()
    }
}

/// A trajectory: poses with timestamps (seconds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Timestamps, one per pose.
    pub timestamps: Vec<f64>,
    /// Poses.
    pub poses: Vec<Pose>,
}

/// Problems reading or writing trajectories, naming the file and line.
#[derive(Debug, Error)]
pub enum TrajectoryError {
    /// The file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        error: std::io::Error,
    },
    /// A line is not `timestamp tx ty tz qx qy qz qw`.
    #[error("{path}:{line}: {msg} (expected 'timestamp tx ty tz qx qy qz qw')")]
    Parse {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The poses at `indices`, in that order.
    pub fn select(&self, indices: impl IntoIterator<Item = usize>) -> Trajectory {
        let mut t = Trajectory::default();
        for i in indices {
            t.timestamps.push(self.timestamps[i]);
            t.poses.push(self.poses[i]);
        }
        t
    }

    /// The poses of `self` and `other` whose timestamps associate within
    /// `max_difference` seconds (the TUM benchmark's greedy association,
    /// [`crate::datasets::associate`]), as two trajectories of equal length.
    pub fn associate(&self, other: &Trajectory, max_difference: f64) -> (Trajectory, Trajectory) {
        let pairs = crate::datasets::associate(&self.timestamps, &other.timestamps, max_difference);
        (
            self.select(pairs.iter().map(|p| p.0)),
            other.select(pairs.iter().map(|p| p.1)),
        )
    }

    /// Parses TUM text; `path` only labels errors.
    pub fn parse_tum(text: &str, path: &Path) -> Result<Self, TrajectoryError> {
        let mut t = Trajectory::default();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let err = |msg: String| TrajectoryError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                msg,
            };
            let values: Vec<f64> = line
                .split_whitespace()
                .map(|f| {
                    f.parse::<f64>()
                        .map_err(|_| err(format!("'{f}' is not a number")))
                })
                .collect::<Result<_, _>>()?;
            if values.len() != 8 {
                return Err(err(format!("{} fields", values.len())));
            }
            if values.iter().any(|v| !v.is_finite()) {
                return Err(err("non-finite value".into()));
            }
            let q = DQuat::from_xyzw(values[4], values[5], values[6], values[7]);
            let norm = q.length();
            if norm < 1e-6 {
                return Err(err("zero quaternion".into()));
            }
            if let Some(&last) = t.timestamps.last() {
                if values[0] <= last {
                    return Err(err(format!("timestamp {} not after {last}", values[0])));
                }
            }
            t.timestamps.push(values[0]);
            t.poses.push(Pose {
                rotation: DMat3::from_quat(q / norm),
                translation: DVec3::new(values[1], values[2], values[3]),
            });
        }
        Ok(t)
    }

    /// Reads a TUM trajectory file.
    pub fn read_tum(path: impl AsRef<Path>) -> Result<Self, TrajectoryError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| TrajectoryError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse_tum(&text, path)
    }

    /// The trajectory as TUM text (full f64 precision).
    pub fn to_tum(&self) -> String {
        let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
        for (t, p) in self.timestamps.iter().zip(&self.poses) {
            let q = DQuat::from_mat3(&p.rotation).normalize();
            let v = p.translation;
            s.push_str(&format!(
                "{t} {} {} {} {} {} {} {}\n",
                v.x, v.y, v.z, q.x, q.y, q.z, q.w
            ));
        }
        s
    }

    /// Parses KITTI odometry poses: one row-major 3x4 `[R | t]` per line
    /// (camera to world), no timestamps; poses get timestamps 0, 1, 2, ….
    pub fn parse_kitti(text: &str, path: &Path) -> Result<Self, TrajectoryError> {
        let mut t = Trajectory::default();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() {
                continue;
            }
            let err = |msg: String| TrajectoryError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                msg: format!("{msg} (KITTI poses need 12 numbers: a row-major 3x4 [R|t])"),
            };
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|f| {
                    f.parse::<f64>()
                        .map_err(|_| err(format!("'{f}' is not a number")))
                })
                .collect::<Result<_, _>>()?;
            if v.len() != 12 {
                return Err(err(format!("{} fields", v.len())));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(err("non-finite value".into()));
            }
            let r = DMat3::from_cols(
                DVec3::new(v[0], v[4], v[8]),
                DVec3::new(v[1], v[5], v[9]),
                DVec3::new(v[2], v[6], v[10]),
            );
            t.timestamps.push(t.poses.len() as f64);
            t.poses.push(Pose {
                rotation: r,
                translation: DVec3::new(v[3], v[7], v[11]),
            });
        }
        Ok(t)
    }

    /// Reads a KITTI poses file (`poses/NN.txt`).
    pub fn read_kitti(path: impl AsRef<Path>) -> Result<Self, TrajectoryError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| TrajectoryError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse_kitti(&text, path)
    }

    /// The poses as KITTI text (timestamps are dropped, as the format has none).
    pub fn to_kitti(&self) -> String {
        let mut s = String::new();
        for p in &self.poses {
            let (r, t) = (p.rotation, p.translation);
            for row in 0..3 {
                let sep = if row < 2 { " " } else { "\n" };
                s.push_str(&format!(
                    "{} {} {} {}{sep}",
                    r.col(0)[row],
                    r.col(1)[row],
                    r.col(2)[row],
                    t[row]
                ));
            }
        }
        s
    }

    /// Writes a KITTI poses file atomically.
    pub fn write_kitti(&self, path: impl AsRef<Path>) -> Result<(), TrajectoryError> {
        write_atomically(path.as_ref(), self.to_kitti().as_bytes())
    }

    /// Reads a trajectory, TUM unless the file holds 12 numbers per line (KITTI).
    pub fn read_any(path: impl AsRef<Path>) -> Result<Self, TrajectoryError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|error| TrajectoryError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty() && !l.starts_with('#'));
        match first.map(|l| l.split_whitespace().count()) {
            Some(12) => Self::parse_kitti(&text, path),
            _ => Self::parse_tum(&text, path),
        }
    }

    /// Writes a TUM file atomically (temporary file, then rename).
    pub fn write_tum(&self, path: impl AsRef<Path>) -> Result<(), TrajectoryError> {
        write_atomically(path.as_ref(), self.to_tum().as_bytes())
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it over
/// `path`, so readers never see a half-written file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), TrajectoryError> {
    crate::fileio::replace_file(path, bytes).map_err(|error| TrajectoryError::Io {
        path: path.to_path_buf(),
        error,
    })
}
