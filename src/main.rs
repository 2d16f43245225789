//! The `splatting-tapir` command line: the subcommands and their dispatch
//! (each lives in `cli/`).

use anyhow::Context;
use clap::{Parser, Subcommand};

use splatting_tapir::gpu::{ContextOptions, GpuContext};

#[macro_use]
mod cli;

/// Video to camera poses, point cloud and 3D Gaussian Splatting on the GPU.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The whole pipeline, weight-free, on a synthetic room: tracks, poses, splats.
    Demo(cli::run::DemoArgs),
    /// The method end to end on a video, a folder of frames, a TUM RGB-D folder or a KITTI
    /// sequence: tracks, depth (sensor, Depth-Anything or triangulated), SIM-Sync poses, splats.
    Run(cli::run::RunArgs),
    /// Print the GPU adapter the engine picks, its limits and features.
    Info,
    /// Run every kernel family on the GPU and compare with the CPU reference.
    Selftest,
    /// Depth maps for an image or a folder of frames (Depth-Anything V1/V2).
    Depth(cli::depth::DepthArgs),
    /// Point tracks through a folder of frames or a video (TAPIR / BootsTAPIR).
    Track(cli::track::TrackArgs),
    /// Render a synthetic RGB-D sequence with known poses (TUM layout).
    Synth(cli::synth::SynthArgs),
    /// Compare an estimated trajectory with ground truth (APE and RPE, as evo computes them).
    Eval(cli::eval::EvalArgs),
    /// Score tracks against a synthetic sequence's ground truth (TAP-Vid metrics).
    EvalTracks(cli::eval_tracks::EvalTracksArgs),
    /// Train 3D Gaussian splats from posed images (TUM folder, COLMAP model, transforms.json).
    Splat(cli::splat::SplatArgs),
    /// Render a splat PLY from cameras, and a fly-through video (ffmpeg).
    Render(cli::render::RenderArgs),
    /// Walk through a splat scene in a window: fly and orbit controls, the
    /// training cameras and their path, screenshots (feature `viewer`).
    #[cfg(feature = "viewer")]
    View(cli::view::ViewArgs),
}

fn main() {
    private_runtime_dir();
    if let Err(e) = run() {
        // A user's error is its message and causes; the backtrace anyhow
        // captures when RUST_BACKTRACE is set (common on developer machines)
        // is for panics, or for RUST_LIB_BACKTRACE=1.
        eprintln!("Error: {e}");
        let causes: Vec<String> = e.chain().skip(1).map(|c| c.to_string()).collect();
        if !causes.is_empty() {
            eprintln!("\nCaused by:");
            for (i, c) in causes.iter().enumerate() {
                eprintln!("    {i}: {c}");
            }
        }
        if std::env::var_os("RUST_LIB_BACKTRACE").is_some_and(|v| v != "0") {
            eprintln!("\n{}", e.backtrace());
        }
        std::process::exit(1);
    }
}

fn run() -> anyhow::Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    let gpu = || GpuContext::new(&ContextOptions::default()).context("creating the GPU context");
    match cli.command {
        Command::Demo(args) => cli::run::demo(&gpu()?, args),
        Command::Run(args) => cli::run::run(&gpu()?, args),
        Command::Info => cli::info::run(&gpu()?),
        Command::Selftest => cli::selftest::run(&gpu()?),
        Command::Depth(args) => cli::depth::run(&gpu()?, args),
        Command::Track(args) => cli::track::run(&gpu()?, args),
        Command::Synth(args) => cli::synth::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::EvalTracks(args) => cli::eval_tracks::run(args),
        Command::Splat(args) => cli::splat::run(&gpu()?, args),
        Command::Render(args) => cli::render::run(&gpu()?, args),
        #[cfg(feature = "viewer")]
        Command::View(args) => cli::view::run(args),
    }
}

/// Mesa's Vulkan loader prints "XDG_RUNTIME_DIR is invalid or not set" twice
/// on every start without one (a headless machine, a container, CI): harmless,
/// but it reads as a failure. Without one, the process gets its own (mode
/// 0700 under the temporary folder), set before any thread starts.
fn private_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir()) {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
        let dir = std::env::temp_dir().join(format!("splatting-tapir-runtime-{uid}"));
        let ok = std::fs::create_dir_all(&dir).is_ok()
            && std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).is_ok();
        if ok {
            std::env::set_var("XDG_RUNTIME_DIR", dir);
        }
    }
}
