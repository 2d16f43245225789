//! What joins the stages.

mod cache;
mod crash;
mod learned;
mod outputs;
mod run;
mod triangulate;
