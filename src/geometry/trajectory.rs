//! Timestamped camera-to-world poses, the TUM trajectory format
//! (`timestamp tx ty tz qx qy qz qw`, one pose per line, `#` comments), KITTI
//! odometry poses, and the TUM benchmark's timestamp association.

use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use super::Pose;
use crate::fileio::{read_text, write_atomically, FileError};

/// A trajectory: poses with timestamps (seconds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Timestamps, one per pose.
    pub timestamps: Vec<f64>,
    /// Poses.
    pub poses: Vec<Pose>,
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
    /// [`associate`]), as two trajectories of equal length.
    pub fn associate(&self, other: &Trajectory, max_difference: f64) -> (Trajectory, Trajectory) {
        let pairs = associate(&self.timestamps, &other.timestamps, max_difference);
        (
            self.select(pairs.iter().map(|p| p.0)),
            other.select(pairs.iter().map(|p| p.1)),
        )
    }

    /// Parses TUM text; `path` only labels errors.
    pub fn parse_tum(text: &str, path: &Path) -> Result<Self, FileError> {
        let mut t = Trajectory::default();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let err = |msg: String| {
                FileError::parse(
                    path,
                    i + 1,
                    format!("{msg} (expected 'timestamp tx ty tz qx qy qz qw')"),
                )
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
    pub fn read_tum(path: impl AsRef<Path>) -> Result<Self, FileError> {
        let path = path.as_ref();
        let text = read_text(path)?;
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
    pub fn parse_kitti(text: &str, path: &Path) -> Result<Self, FileError> {
        let mut t = Trajectory::default();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() {
                continue;
            }
            let err = |msg: String| {
                FileError::parse(
                    path,
                    i + 1,
                    format!("{msg} (KITTI poses need 12 numbers: a row-major 3x4 [R|t])"),
                )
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
    pub fn read_kitti(path: impl AsRef<Path>) -> Result<Self, FileError> {
        let path = path.as_ref();
        let text = read_text(path)?;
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
    pub fn write_kitti(&self, path: impl AsRef<Path>) -> Result<(), FileError> {
        write_atomically(path.as_ref(), self.to_kitti().as_bytes())
    }

    /// Reads a trajectory, TUM unless the file holds 12 numbers per line (KITTI).
    pub fn read_any(path: impl AsRef<Path>) -> Result<Self, FileError> {
        let path = path.as_ref();
        let text = read_text(path)?;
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
    pub fn write_tum(&self, path: impl AsRef<Path>) -> Result<(), FileError> {
        write_atomically(path.as_ref(), self.to_tum().as_bytes())
    }
}

/// Associates two sorted or unsorted timestamp lists as the benchmark's
/// `associate.py` does: every pair closer than `max_difference`, taken
/// greedily by increasing |difference| (ties by first, then second
/// timestamp), each timestamp used at most once. Returns index pairs sorted
/// by the first list's timestamps.
pub fn associate(first: &[f64], second: &[f64], max_difference: f64) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..second.len()).collect();
    order.sort_by(|&a, &b| second[a].total_cmp(&second[b]));
    let sorted: Vec<f64> = order.iter().map(|&i| second[i]).collect();
    let mut candidates = Vec::new();
    for (i, &a) in first.iter().enumerate() {
        let lo = sorted.partition_point(|&b| b <= a - max_difference);
        for (k, &b) in sorted.iter().enumerate().skip(lo) {
            if b >= a + max_difference {
                break;
            }
            if (a - b).abs() < max_difference {
                candidates.push(((a - b).abs(), a, b, i, order[k]));
            }
        }
    }
    candidates.sort_by(|x, y| {
        x.0.total_cmp(&y.0)
            .then(x.1.total_cmp(&y.1))
            .then(x.2.total_cmp(&y.2))
    });
    let (mut used_a, mut used_b) = (vec![false; first.len()], vec![false; second.len()]);
    let mut matches = Vec::new();
    for (_, _, _, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            matches.push((i, j));
        }
    }
    matches.sort_by(|x, y| first[x.0].total_cmp(&first[y.0]).then(x.0.cmp(&y.0)));
    matches
}
