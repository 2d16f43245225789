//! What joins the stages.

mod cache;
mod run;
