//! The geometry vocabulary every stage speaks: the camera model, rigid
//! poses and Sim(3) transforms, trajectories with their TUM/KITTI I/O and
//! timestamp association, and depth maps. Below the stages: it knows no
//! GPU, no dataset and no evaluation.

pub mod camera;
pub mod depth;
pub mod image;
pub mod pose;
pub mod trajectory;

pub use camera::{Camera, Distortion};
pub use depth::{DepthMap, DepthUnit};
pub use image::ImageSize;
pub use pose::{Pose, Sim3};
pub use trajectory::{associate, Trajectory};
