//! The `splatting-tapir` command line.

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use splatting_tapir::gpu::{ContextOptions, GpuContext};

/// Video to camera poses, point cloud and 3D Gaussian Splatting on the GPU.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the GPU adapter the engine picks, its limits and features.
    Info,
    /// Run every kernel family on the GPU and compare with the CPU reference.
    Selftest,
}

fn main() -> anyhow::Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    let ctx = GpuContext::new(&ContextOptions::default()).context("creating the GPU context")?;
    match cli.command {
        Command::Info => println!("{}", ctx.describe()),
        Command::Selftest => {
            println!("{}\n", ctx.describe());
            let checks = splatting_tapir::selftest::run(&ctx)?;
            println!(
                "{:<40} {:>12} {:>10}  result",
                "kernel", "rel. error", "GPU ms"
            );
            for c in &checks {
                let verdict = if c.passed() { "ok" } else { "FAILED" };
                println!(
                    "{:<40} {:>12.2e} {:>10.1}  {verdict}",
                    c.name, c.rel_error, c.gpu_ms
                );
            }
            let failed = checks.iter().filter(|c| !c.passed()).count();
            if failed > 0 {
                bail!(
                    "{failed} of {} kernel checks exceeded the 1e-4 tolerance",
                    checks.len()
                );
            }
            println!("\nall {} kernel checks passed", checks.len());
        }
    }
    Ok(())
}
