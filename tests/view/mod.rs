//! The viewer: its camera controls (pure geometry), its two renderers
//! against the offline render, and the `view` command in a window under
//! Xvfb, driven by a script.

mod cli;
mod controls;
mod render;
