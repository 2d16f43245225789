//! What joins the stages: the stage cache every stage resumes through, and
//! the method end to end ([`run`]).

pub mod cache;
pub mod run;

pub use cache::{file_identity, StageCache};
