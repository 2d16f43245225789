//! `splatting-tapir synth`: a synthetic RGB-D sequence with known poses (TUM layout).

use std::path::PathBuf;

use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};

/// The scenes, as the command line names them.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Scene {
    /// Every surface richly textured; the camera sweeps across the room.
    TexturedRoom,
    /// Plain walls, floor and ceiling, two textured objects; same sweep.
    TexturelessRoom,
    /// Textured room, the camera moving forward along the room.
    Forward,
    /// Textured room, the camera orbiting the objects in its middle.
    Orbit,
}

impl From<Scene> for SceneKind {
    fn from(s: Scene) -> Self {
        match s {
            Scene::TexturedRoom => SceneKind::TexturedRoom,
            Scene::TexturelessRoom => SceneKind::TexturelessRoom,
            Scene::Forward => SceneKind::Forward,
            Scene::Orbit => SceneKind::Orbit,
        }
    }
}

/// Options of the `synth` command.
#[derive(clap::Args)]
pub struct SynthArgs {
    /// The scene.
    #[arg(long, value_enum)]
    scene: Scene,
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
}

/// Runs the command.
pub fn run(a: SynthArgs) -> anyhow::Result<()> {
    let options = SynthOptions {
        scene: a.scene.into(),
        frames: a.frames,
        width: a.width,
        height: a.height,
        distortion: a.distortion,
        corrupt_depth: a.corrupt_depth,
    };
    let start = std::time::Instant::now();
    let summary = write_sequence(&a.out, &options)?;
    println!(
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
