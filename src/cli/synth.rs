//! `splatting-tapir synth`: a synthetic RGB-D sequence with known poses (TUM layout).

use std::path::PathBuf;

use splatting_tapir::fileio::OutputFolder;
use splatting_tapir::synth::{write_sequence_in, SceneKind, SynthOptions};

/// Options of the `synth` command.
#[derive(clap::Args)]
pub struct SynthArgs {
    /// The scene.
    #[arg(long, value_enum)]
    scene: SceneKind,
    /// Number of frames.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Image width.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Render through a distorting lens (recorded in calibration.txt).
    #[arg(long)]
    distortion: bool,
    /// Also write depth_corrupted/ (scale error, smooth bias, noise).
    #[arg(long)]
    corrupt_depth: bool,
    /// Write into a non-empty folder that `synth` did not make (files of the
    /// same name are replaced; nothing else is deleted).
    #[arg(long)]
    overwrite: bool,
}

/// Runs the command.
pub fn run(a: SynthArgs) -> anyhow::Result<()> {
    let options = SynthOptions {
        scene: a.scene,
        frames: a.frames,
        width: a.width,
        height: a.height,
        distortion: a.distortion,
        corrupt_depth: a.corrupt_depth,
    };
    let start = std::time::Instant::now();
    let mut folder = OutputFolder::open(&a.out, None, "synth", a.overwrite)?;
    let summary = write_sequence_in(&mut folder, &options)?;
    let removed = folder.finish()?;
    if !removed.is_empty() {
        eprintln!(
            "removed {} file(s) an earlier synth run wrote there and this one did not",
            removed.len()
        );
    }
    say!(
        "{} frames {}x{} of {:?} written to {} in {:.1} s",
        a.frames,
        a.width,
        a.height,
        options.scene,
        summary.root.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
