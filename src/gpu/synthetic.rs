//! Deterministic random checkpoints with the official tensor names and shapes.
//!
//! Real model weights cannot be committed (or downloaded in CI), so parity
//! tests and benchmarks fill every parameter from a seeded generator that the
//! Python fixture tools in `tools/` implement identically (`tools/synthetic.py`):
//! the full-size file is recreated at test time and loaded through the real
//! loader, and the reference outputs the tools saved apply to it bit for bit.
//!
//! Element `i` of tensor `name` is `offset + scale * u`, with `u` in [-1, 1)
//! drawn from SplitMix64 seeded by `FNV-1a(name) ^ seed`; the offset and
//! scale come from an [`Init`] rule so activations keep realistic magnitudes.

use std::collections::BTreeMap;
use std::path::Path;

use super::weights::WeightError;

pub use crate::seeded::{fnv1a, splitmix64};

/// `n` values uniform in [-1, 1), exact in f32 (24-bit mantissas).
pub fn uniform(name: &str, seed: u64, n: usize) -> Vec<f32> {
    let state = fnv1a(name) ^ seed;
    (0..n as u64)
        .map(|i| (splitmix64(state, i) >> 40) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0)
        .collect()
}

/// How one tensor is filled: `offset + scale * u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Init {
    /// Centre of the values.
    pub offset: f32,
    /// Half-width of the uniform range.
    pub scale: f32,
}

impl Init {
    /// The rule the fixture tools use for conv/linear-style networks:
    /// weights of rank ≥ 2 get standard deviation 1/√fan-in (fan-in = the
    /// product of all but the first dimension), norm weights are near 1,
    /// layer scales near 0.5, embeddings and tokens of unit size, biases
    /// small.
    pub fn standard(name: &str, shape: &[usize]) -> Init {
        let last = name.rsplit('.').next().unwrap_or(name);
        let rank1 = shape.len() <= 1;
        let is_norm = name.contains("norm") || name.contains(".bn") || name.contains("ln");
        if last == "lambda1" || last == "gamma" && !is_norm {
            Init {
                offset: 0.5,
                scale: 0.3,
            }
        } else if rank1 && last == "weight" {
            Init {
                offset: 1.0,
                scale: 0.2,
            }
        } else if rank1 {
            Init {
                offset: 0.0,
                scale: 0.1,
            }
        } else if last == "weight" || last == "kernel" || last == "w" {
            let fan_in: usize = shape[1..].iter().product();
            Init {
                offset: 0.0,
                scale: (3.0 / fan_in.max(1) as f64).sqrt() as f32,
            }
        } else {
            Init {
                offset: 0.0,
                scale: 1.0,
            }
        }
    }

    /// The values of `name` with this rule.
    pub fn values(&self, name: &str, seed: u64, n: usize) -> Vec<f32> {
        let mut v = uniform(name, seed, n);
        for x in &mut v {
            *x = self.offset + self.scale * *x;
        }
        v
    }
}

/// Writes a safetensors file (f32) with every tensor of `spec` filled by
/// [`Init::standard`] and `seed`.
pub fn write_checkpoint(
    path: &Path,
    spec: &[(String, Vec<usize>)],
    seed: u64,
) -> Result<(), WeightError> {
    let tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)> = spec
        .iter()
        .map(|(name, shape)| {
            let n = shape.iter().product();
            let values = Init::standard(name, shape).values(name, seed, n);
            (name.clone(), (shape.clone(), values))
        })
        .collect();
    write_f32(path, &tensors)
}

/// Writes f32 tensors as a safetensors file.
pub fn write_f32(
    path: &Path,
    tensors: &BTreeMap<String, (Vec<usize>, Vec<f32>)>,
) -> Result<(), WeightError> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(name, (shape, data))| {
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape.clone(),
                bytemuck::cast_slice(data),
            )
            .map_err(|e| WeightError::Corrupt {
                path: path.to_path_buf(),
                msg: format!("tensor '{name}': {e}"),
            })?;
            Ok((name.clone(), view))
        })
        .collect::<Result<_, WeightError>>()?;
    safetensors::serialize_to_file(views, None, path).map_err(|e| WeightError::Corrupt {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_python_generator() {
        // Bit patterns printed by tools/synthetic.py for the same names and seeds.
        assert_eq!(fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
        let u = uniform("backbone.embeddings.cls_token", 7, 4);
        assert_eq!(bits(u), [0x3f5b118a, 0xbf3a9cb0, 0xbf4a8dd2, 0x3f79436e]);
        let v = Init::standard("x.weight", &[3, 4]).values("x.weight", 1, 4);
        assert_eq!(bits(v), [0x3e84a272, 0xbeb029ec, 0xbf2dd3e0, 0x3f2966e6]);
    }
}
