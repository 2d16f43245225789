//! Benchmark datasets: TUM RGB-D and KITTI odometry readers.

pub mod kitti;
pub mod tum;

pub use kitti::{KittiCalibration, KittiCamera, KittiSequence};
pub use tum::{Freiburg, TumDataset, TumFrame};
