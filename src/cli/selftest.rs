//! `splatting-tapir selftest`: every kernel family on the GPU against its CPU reference.

use anyhow::bail;

use splatting_tapir::gpu::GpuContext;

/// Runs the command.
pub fn run(ctx: &GpuContext) -> anyhow::Result<()> {
    say!("{}\n", ctx.describe());
    let checks = splatting_tapir::selftest::run(ctx)?;
    say!(
        "{:<40} {:>12} {:>10}  result",
        "kernel",
        "rel. error",
        "GPU ms"
    );
    for c in &checks {
        let verdict = if c.passed() { "ok" } else { "FAILED" };
        say!(
            "{:<40} {:>12.2e} {:>10.1}  {verdict}",
            c.name,
            c.rel_error,
            c.gpu_ms
        );
    }
    let failed = checks.iter().filter(|c| !c.passed()).count();
    if failed > 0 {
        bail!(
            "{failed} of {} kernel checks exceeded the 1e-4 tolerance",
            checks.len()
        );
    }
    say!("\nall {} kernel checks passed", checks.len());
    Ok(())
}
