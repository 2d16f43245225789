//! What joins the stages.

mod cache;
mod crash;
mod run;
