//! Shared test helpers: one GPU context per test binary, seeded random data,
//! and the tolerance check every op test uses.

use std::io::Write;
use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use splatting_tapir::gpu::{ContextOptions, GpuContext};
use splatting_tapir::ops::HostTensor;

/// The shared context. Creating it fails the test (never skips it) when no
/// adapter exists; the adapter is printed so CI logs show what ran.
pub fn ctx() -> &'static GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| {
        let options = ContextOptions {
            poison_pool: true,
            ..ContextOptions::default()
        };
        match GpuContext::new(&options) {
            Ok(c) => {
                // Straight to stderr, past libtest's capture, so every log shows the adapter.
                let _ = writeln!(std::io::stderr(), "GPU tests run on {}", c.describe());
                c
            }
            Err(e) => panic!("GPU tests need an adapter and found none: {e}"),
        }
    })
}

/// Uniform values in [-1, 1) from a seeded generator.
pub fn random(shape: &[usize], seed: u64) -> HostTensor {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let n = shape.iter().product();
    HostTensor::new(
        shape,
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
    )
}

/// Asserts max |got - want| <= tol * max(|want|, 1e-30), the engine's fp32 criterion.
#[track_caller]
pub fn assert_close(got: &HostTensor, want: &HostTensor, tol: f32, what: &str) {
    assert_eq!(got.shape, want.shape, "{what}: shape");
    let scale = want
        .data
        .iter()
        .fold(0f32, |m, v| m.max(v.abs()))
        .max(1e-30);
    let mut worst = (0f32, 0usize);
    for (i, (g, w)) in got.data.iter().zip(&want.data).enumerate() {
        let e = (g - w).abs();
        if e.is_nan() || e > worst.0 {
            worst = (if e.is_nan() { f32::INFINITY } else { e }, i);
        }
    }
    assert!(
        worst.0 <= tol * scale,
        "{what}: max abs error {} at {} (got {}, want {}) exceeds {tol} x max|ref| {scale}",
        worst.0,
        worst.1,
        got.data[worst.1],
        want.data[worst.1]
    );
}

/// The engine's tolerance for fp32 paths, relative to the output's max magnitude.
pub const TOL: f32 = 1e-4;
