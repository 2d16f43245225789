//! What joins the stages.

mod cache;
