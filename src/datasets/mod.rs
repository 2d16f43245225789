//! Benchmark datasets: TUM RGB-D and KITTI odometry readers, timestamp
//! association, and 16-bit depth PNGs.

pub mod depth;
pub mod kitti;
pub mod tum;

pub use depth::DepthMap;
pub use kitti::{KittiCalibration, KittiCamera, KittiSequence};
pub use tum::{associate, Freiburg, TumDataset, TumFrame};
