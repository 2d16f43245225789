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

/// Largest |a - b| of two equally long slices.
pub fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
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
    // Printed so that bounds can be set from what a run measured.
    eprintln!(
        "{what}: max abs error {:.2e} x max|ref| (bound {tol:.0e})",
        worst.0 / scale
    );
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

/// One fixture file: f32 / i32 / i64 tensors as f64, and its metadata.
pub struct Fixture {
    pub tensors: std::collections::HashMap<String, (Vec<usize>, Vec<f64>)>,
    pub meta: std::collections::HashMap<String, String>,
}

impl Fixture {
    /// Loads `tests/fixtures/<family>/<name>.safetensors`.
    pub fn load_from(family: &str, name: &str) -> Self {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(family)
            .join(format!("{name}.safetensors"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap_or_default();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors = std::collections::HashMap::new();
        for (name, view) in st.tensors() {
            let data = view.data();
            let values: Vec<f64> = match view.dtype() {
                safetensors::Dtype::F32 => data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                safetensors::Dtype::F64 => data
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
                safetensors::Dtype::I32 => data
                    .chunks_exact(4)
                    .map(|c| i32::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                safetensors::Dtype::U8 => data.iter().map(|&v| v as f64).collect(),
                safetensors::Dtype::I16 => data
                    .chunks_exact(2)
                    .map(|c| i16::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                safetensors::Dtype::I64 => data
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
                    .collect(),
                other => panic!("{name}: dtype {other:?}"),
            };
            tensors.insert(name.to_string(), (view.shape().to_vec(), values));
        }
        Self { tensors, meta }
    }

    pub fn get(&self, name: &str) -> &[f64] {
        &self
            .tensors
            .get(name)
            .unwrap_or_else(|| panic!("no tensor {name}"))
            .1
    }

    pub fn meta(&self, key: &str) -> f64 {
        let v = &self.meta[key];
        match v.split_once('/') {
            Some((a, b)) => a.parse::<f64>().unwrap() / b.parse::<f64>().unwrap(),
            None => v.parse().unwrap_or_else(|_| panic!("{key} = {v}")),
        }
    }
}

/// A synthetic textured room in the TUM layout (the pipeline's usual test
/// input): `frames` frames of `size` (width, height) written to `path`,
/// with `depth_corrupted/` beside the exact depth when `corrupt_depth`.
pub fn textured_room(
    path: &std::path::Path,
    frames: usize,
    size: (u32, u32),
    corrupt_depth: bool,
) -> splatting_tapir::synth::SynthSummary {
    let options = splatting_tapir::synth::SynthOptions {
        scene: splatting_tapir::synth::SceneKind::TexturedRoom,
        frames,
        width: size.0,
        height: size.1,
        distortion: false,
        corrupt_depth,
    };
    splatting_tapir::synth::write_sequence(path, &options).unwrap()
}
