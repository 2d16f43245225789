//! What joins the stages: the stage cache every stage resumes through.

pub mod cache;

pub use cache::StageCache;
