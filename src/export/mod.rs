//! Writers (and readers, for round trips) of the formats splatting tools
//! take as input: COLMAP's model (text written; text and binary read), nerfstudio's `transforms.json`, and
//! coloured binary PLY point clouds. Every write is atomic.

pub mod colmap;
pub mod nerfstudio;
pub mod ply;

pub use colmap::{ColmapImage, ColmapModel, ColmapPoint};
pub use nerfstudio::{NerfstudioFrame, NerfstudioTransforms};
pub use ply::ColoredPoint;
