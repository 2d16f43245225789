//! SplattingTAPIR: video to camera poses, point cloud and 3D Gaussian Splatting.

pub mod pose;
