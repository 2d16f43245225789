//! `splatting-tapir view`: walks through a splat scene in a window.
//!
//! Fly (WASD, Q/E down/up, mouse look, Shift faster, Ctrl slower) and orbit
//! (Tab switches; drag, wheel to zoom, double click to focus on the surface
//! under the cursor) controls; arrows or 1–9 jump to the training cameras,
//! Space plays the camera path through them; F12 writes a screenshot (the
//! view as the window shows it, without the overlay) with its camera; R
//! switches between the tile rasterizer and the quad renderer; Escape quits.
//! `--script` runs the same inputs from a file, one line per frame (how the
//! tests drive it under Xvfb).

use std::path::PathBuf;

use splatting_tapir::view::app::ViewerOptions;
use splatting_tapir::view::RenderPath;

use super::render::parse_size;

/// Options of the `view` command.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// A splat PLY (INRIA layout or SuperSplat compressed).
    splats: PathBuf,
    /// Training cameras to jump to and fly through: a COLMAP model folder, a
    /// transforms.json, or a TUM trajectory (with --intrinsics and --size).
    #[arg(long)]
    cameras: Option<PathBuf>,
    /// For a TUM trajectory: a calibration.txt, or fx,fy,cx,cy (OpenCV convention).
    #[arg(long)]
    intrinsics: Option<String>,
    /// Image size WxH of a TUM trajectory's camera.
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Window size WxH (default: the first camera's image size, or 1280x720).
    #[arg(long, value_parser = parse_size)]
    window: Option<(u32, u32)>,
    /// Renderer to start with (R switches).
    #[arg(long, value_enum, default_value_t = RenderPath::Tiles)]
    renderer: RenderPath,
    /// Background colour r,g,b in 0..1.
    #[arg(long, value_parser = super::splat::parse_rgb, default_value = "0,0,0")]
    background: [f32; 3],
    /// Frames of the camera path Space plays.
    #[arg(long, default_value_t = 240)]
    path_frames: usize,
    /// Folder screenshots are written to.
    #[arg(long, default_value = ".")]
    screenshots: PathBuf,
    /// Inputs to run, one line per frame: `key <KeyCode> [seconds held]`
    /// (winit's key names: KeyW, ArrowRight, Space, F12, Digit3, Tab, KeyR,
    /// Escape), `drag <dx> <dy>`, `scroll <steps>`, `double-click <x> <y>`,
    /// `camera <index>`, `screenshot <name>`, `resize <w> <h>`, `wait <frames>`, `quit`.
    #[arg(long)]
    script: Option<PathBuf>,
}

/// Runs the command: the window and its inputs are the library's
/// (`view::app`); a closed stdout ends only the printing.
pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    let options = ViewerOptions {
        splats: args.splats,
        cameras: args.cameras,
        intrinsics: args.intrinsics,
        size: args.size,
        window: args.window,
        renderer: args.renderer,
        background: args.background,
        path_frames: args.path_frames,
        screenshots: args.screenshots,
        script: args.script,
    };
    splatting_tapir::view::app::run(options, &mut |line| say!("{line}"))
        .map_err(|e| anyhow::anyhow!("{e}"))
}
