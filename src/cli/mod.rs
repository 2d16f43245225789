//! One file per subcommand: thin shells that parse options and call the
//! library's stage functions (the same ones the pipeline calls).

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// `println!` that a closed stdout (`| head -1`) does not end: the first
/// failed write stops the printing, never the command, so its later files
/// are still written. (Rust ignores SIGPIPE, so the write fails with EPIPE
/// instead of killing the process, and a pipe to ffmpeg fails the same way.)
macro_rules! say {
    ($($t:tt)*) => { $crate::cli::print_line(format_args!($($t)*)) };
}

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes one line to stdout; after a failed write, nothing more.
pub fn print_line(args: std::fmt::Arguments) {
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if writeln!(out, "{args}").and_then(|_| out.flush()).is_err() {
        STDOUT_CLOSED.store(true, Ordering::Relaxed);
    }
}

pub mod depth;
pub mod eval;
pub mod eval_tracks;
pub mod info;
pub mod progress;
pub mod render;
pub mod run;
pub mod selftest;
pub mod splat;
pub mod synth;
pub mod track;
#[cfg(feature = "viewer")]
pub mod view;

/// Which frames of a folder or video a command reads (`--stride`, `--max-frames`).
#[derive(clap::Args)]
pub struct FrameSelection {
    /// Take every k-th frame.
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// At most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Use a damaged video's frames up to the damage instead of refusing it.
    #[arg(long)]
    truncated_ok: bool,
}

impl FrameSelection {
    /// The frame-source options these flags ask for.
    pub fn options(&self) -> splatting_tapir::frames::FrameOptions {
        splatting_tapir::frames::FrameOptions {
            stride: self.stride,
            max_frames: self.max_frames,
            truncated_ok: self.truncated_ok,
            ..Default::default()
        }
    }
}
