//! `splatting-tapir info`: the adapter the engine picks, its limits and features.

use splatting_tapir::gpu::GpuContext;

/// Runs the command.
pub fn run(ctx: &GpuContext) -> anyhow::Result<()> {
    say!("{}", ctx.describe());
    Ok(())
}
