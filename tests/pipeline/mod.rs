//! What joins the stages.

mod cache;
mod crash;
mod learned;
mod outputs;
mod photos;
mod run;
mod triangulate;
