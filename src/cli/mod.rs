//! One file per subcommand: thin shells that parse options and call the
//! library's stage functions (the same ones the pipeline calls).

pub mod depth;
pub mod eval;
pub mod eval_tracks;
pub mod info;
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
}

impl FrameSelection {
    /// The frame-source options these flags ask for.
    pub fn options(&self) -> splatting_tapir::frames::FrameOptions {
        splatting_tapir::frames::FrameOptions {
            stride: self.stride,
            max_frames: self.max_frames,
            ..Default::default()
        }
    }
}
