//! Training checkpoints: the parameters, Adam moments and step in one
//! safetensors file (written atomically), from which `splat --resume`
//! continues exactly where the run stopped.

use std::collections::HashMap;
use std::path::Path;

use super::splats::{sh_coeffs, HostSplats};
use super::train::TrainState;
use crate::fileio::{write_atomically, FileError};

const PARAMS: [&str; 5] = ["means", "log_scales", "quats", "opacity_logits", "sh"];

fn flat(s: &HostSplats) -> [Vec<f32>; 5] {
    [
        s.means.iter().flatten().copied().collect(),
        s.log_scales.iter().flatten().copied().collect(),
        s.quats.iter().flatten().copied().collect(),
        s.opacity_logits.clone(),
        s.sh.clone(),
    ]
}

/// The checkpoint's bytes.
pub fn encode(state: &TrainState) -> Result<Vec<u8>, String> {
    encode_keyed(state, None)
}

/// The checkpoint's bytes, with `key` (a hash of what the run trains on and
/// with) in its metadata, so that a
/// resume can tell its own checkpoint from another scene's.
pub fn encode_keyed(state: &TrainState, key: Option<&str>) -> Result<Vec<u8>, String> {
    let n = state.splats.len();
    let widths = super::gpu::param_widths(state.splats.sh_degree);
    let params = flat(&state.splats);
    let mut named: Vec<(String, Vec<usize>, &[f32])> = Vec::new();
    for (k, name) in PARAMS.iter().enumerate() {
        named.push((name.to_string(), vec![n, widths[k]], &params[k]));
        named.push((
            format!("adam_m.{name}"),
            vec![n, widths[k]],
            &state.moments[k].0,
        ));
        named.push((
            format!("adam_v.{name}"),
            vec![n, widths[k]],
            &state.moments[k].1,
        ));
    }
    let views = named
        .iter()
        .map(|(name, shape, data)| {
            safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape.clone(),
                bytemuck::cast_slice(data),
            )
            .map(|v| (name.clone(), v))
            .map_err(|e| format!("tensor {name}: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut meta = HashMap::from([
        ("step".to_string(), state.step.to_string()),
        ("sh_degree".to_string(), state.splats.sh_degree.to_string()),
        (
            "format".to_string(),
            "splatting-tapir checkpoint 1".to_string(),
        ),
    ]);
    if let Some(key) = key {
        meta.insert("key".to_string(), key.to_string());
    }
    safetensors::serialize(views, Some(meta)).map_err(|e| e.to_string())
}

/// Writes a checkpoint atomically.
pub fn save(path: &Path, state: &TrainState) -> Result<(), FileError> {
    save_keyed(path, state, None)
}

/// Writes a checkpoint with its run's key atomically.
pub fn save_keyed(path: &Path, state: &TrainState, key: Option<&str>) -> Result<(), FileError> {
    let bytes = encode_keyed(state, key).map_err(|e| FileError::invalid(path, e))?;
    write_atomically(path, &bytes)
}

/// A checkpoint's step and key (`None`: written without one), from its
/// header alone.
pub fn peek(path: &Path) -> Result<(usize, Option<String>), FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| {
        FileError::invalid(
            path,
            format!("{e} (not a splat checkpoint, or damaged: delete it to start over)"),
        )
    })?;
    let meta = header.metadata().clone().unwrap_or_default();
    let step = meta
        .get("step")
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| FileError::invalid(path, "no 'step' in the metadata (not a checkpoint)"))?;
    Ok((step, meta.get("key").cloned()))
}

/// Reads a checkpoint; errors name the file and the tensor.
pub fn load(path: &Path) -> Result<TrainState, FileError> {
    let bytes = std::fs::read(path).map_err(|e| FileError::io(path, e))?;
    let bad = |msg: String| {
        FileError::invalid(
            path,
            format!("{msg} (not a splat checkpoint, or damaged: delete it to start over)"),
        )
    };
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let field = |k: &str| -> Result<usize, FileError> {
        meta.get(k)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| bad(format!("no '{k}' in the metadata")))
    };
    let (step, degree) = (field("step")?, field("sh_degree")?);
    if degree > 3 {
        return Err(bad(format!("SH degree {degree}")));
    }
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let widths = super::gpu::param_widths(degree);
    let read = |name: &str, width: usize, n: Option<usize>| -> Result<Vec<f32>, FileError> {
        let t = st
            .tensor(name)
            .map_err(|_| bad(format!("no tensor '{name}'")))?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape().len() != 2 || t.shape()[1] != width {
            return Err(bad(format!(
                "tensor '{name}' is {:?} {:?}, expected F32 [N, {width}]",
                t.dtype(),
                t.shape()
            )));
        }
        if n.is_some_and(|n| n != t.shape()[0]) {
            return Err(bad(format!(
                "tensor '{name}' has {} rows, the means {}",
                t.shape()[0],
                n.unwrap_or(0)
            )));
        }
        Ok(bytemuck::pod_collect_to_vec(t.data()))
    };
    let means = read("means", 3, None)?;
    let n = means.len() / 3;
    let mut params = vec![means];
    for (k, name) in PARAMS.iter().enumerate().skip(1) {
        params.push(read(name, widths[k], Some(n))?);
    }
    let mut moments = Vec::new();
    for (k, name) in PARAMS.iter().enumerate() {
        moments.push((
            read(&format!("adam_m.{name}"), widths[k], Some(n))?,
            read(&format!("adam_v.{name}"), widths[k], Some(n))?,
        ));
    }
    let c3 = |v: &[f32]| v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
    let splats = HostSplats {
        means: c3(&params[0]),
        log_scales: c3(&params[1]),
        quats: params[2]
            .chunks(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect(),
        opacity_logits: params[3].clone(),
        sh_degree: degree,
        sh: params[4].clone(),
    };
    debug_assert_eq!(splats.sh.len(), n * sh_coeffs(degree) * 3);
    Ok(TrainState {
        step,
        splats,
        moments,
    })
}
