//! TAPIR / BootsTAPIR: checkpoints against tapnet's torch state_dict
//! (tensor lists written by tools/tapir_fixtures.py), parity, kernels,
//! queries, the online tracker and the `track` command. Shared helpers here.

mod anchor;
mod cli;
mod config;
mod kernels;
mod klt;
mod online;
mod parity;
mod points;
mod sift;

use std::path::Path;

use splatting_tapir::gpu::{synthetic, Tensor, WeightError, Weights};
use splatting_tapir::ops::HostTensor;
use splatting_tapir::track::cost_volume::{CostVolumeHead, SoftArgmax};
use splatting_tapir::track::refine::{MixerInput, TemporalMix, TemporalWeights, TrackState};
use splatting_tapir::track::{
    default_resolutions, read_queries, Backbone, Clip, FrameResize, Observation, OnlineTracker,
    PatchSampling, Query, QuerySpec, Tapir, TapirConfig, TapirVariant, Temporal, TrackError,
    TrackOptions, Tracker, Tracks, VisibleTracks,
};

use splatting_tapir::geometry::ImageSize;

use crate::common::{assert_close, ctx, max_diff};

/// The seed of tools/tapir_fixtures.py.
pub(crate) const SEED: u64 = 20241215;

pub(super) fn reference_list(name: &str) -> Vec<(String, Vec<usize>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(format!("{name}.tensors.json"));
    let mut v: Vec<(String, Vec<usize>)> =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v.sort();
    v
}

/// Frames of a fixture video, `[F, 3, H, W]` in [-1, 1] as tapnet scales them.
pub(super) fn video(folder: &str, frames: usize) -> HostTensor {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(folder);
    let mut data = Vec::new();
    let mut size = (0, 0);
    for f in 0..frames {
        let img = image::open(dir.join(format!("frame_{f}.png")))
            .unwrap()
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        size = (h, w);
        let mut planes = vec![0f32; 3 * h * w];
        for (i, p) in img.pixels().enumerate() {
            for c in 0..3 {
                planes[c * h * w + i] = p[c] as f32 / 255.0 * 2.0 - 1.0;
            }
        }
        data.extend(planes);
    }
    HostTensor::new(&[frames, 3, size.0, size.1], data)
}

/// Frame 0 of a `[F, H, W, C]` grid, every 4th cell, first 8 channels (the fixture's sampling).
pub(super) fn sub4(x: &HostTensor) -> HostTensor {
    let (h, w, c) = (x.shape[1], x.shape[2], x.shape[3]);
    let mut data = Vec::new();
    for y in (0..h).step_by(4) {
        for xx in (0..w).step_by(4) {
            data.extend_from_slice(&x.data[(y * w + xx) * c..(y * w + xx) * c + 8]);
        }
    }
    HostTensor::new(&[1, h.div_ceil(4), w.div_ceil(4), 8], data)
}

pub(super) fn fixture(name: &str) -> Weights {
    Weights::open(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/tapir")
            .join(format!("{name}.safetensors")),
    )
    .unwrap()
}

pub(super) fn read(w: &Weights, key: &str) -> HostTensor {
    let shape = w
        .shape_of(key)
        .unwrap_or_else(|| panic!("fixture has no {key}"));
    HostTensor::new(&shape, w.host(key, &shape).unwrap())
}

/// All frames of a fixture video.
pub(super) fn clip(folder: &str) -> Clip {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(folder);
    let mut frames = Vec::new();
    while let Ok(img) = image::open(dir.join(format!("frame_{}.png", frames.len()))) {
        frames.push(img.to_rgb8());
    }
    Clip::new(frames).unwrap()
}

pub(super) struct Meta {
    frames: String,
    /// The checkpoint's initialisation: "standard" or "motion" (see [`write_checkpoint`]).
    init: String,
    resolutions: Vec<(usize, usize)>,
    softmax_temperature: f32,
}

pub(super) fn meta(name: &str) -> Meta {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(format!("{name}.json"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    Meta {
        frames: v["frames"].as_str().unwrap().to_string(),
        init: v["init"].as_str().unwrap_or("standard").to_string(),
        resolutions: v["resolutions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r[0].as_u64().unwrap() as usize,
                    r[1].as_u64().unwrap() as usize,
                )
            })
            .collect(),
        softmax_temperature: v["softmax_temperature"].as_f64().unwrap() as f32,
    }
}

/// The fixture's seeded checkpoint of `config`. The "motion" initialisation
/// is tools/tapir_fixtures.py's `motion_values`: the standard values with
/// the cost-volume regression convs made non-negative and the mixer's output
/// layer scaled by 0.1, under which tracks follow the video instead of
/// collapsing into a corner.
pub(super) fn write_checkpoint(path: &Path, config: &TapirConfig, init: &str) {
    const ABS: [&str; 2] = [
        "torch_cost_volume_track_mods.hid1.weight",
        "torch_cost_volume_track_mods.hid2.weight",
    ];
    const SCALED: [&str; 2] = [
        "torch_pips_mixer.linear_1.weight",
        "torch_pips_mixer.linear_1.bias",
    ];
    let motion = match init {
        "standard" => false,
        "motion" => true,
        other => panic!("unknown fixture init {other:?}"),
    };
    let tensors = config
        .tensors()
        .into_iter()
        .map(|(name, shape)| {
            let n = shape.iter().product();
            let mut v = synthetic::Init::standard(&name, &shape).values(&name, SEED, n);
            if motion && ABS.contains(&name.as_str()) {
                v.iter_mut().for_each(|x| *x = x.abs());
            }
            if motion && SCALED.contains(&name.as_str()) {
                v.iter_mut().for_each(|x| *x *= 0.1);
            }
            (name, (shape, v))
        })
        .collect();
    synthetic::write_f32(path, &tensors).unwrap();
}

/// Deterministic values in [-1, 1) for kernel tests.
pub(super) fn noise(name: &str, shape: &[usize], scale: f32) -> HostTensor {
    let n = shape.iter().product();
    HostTensor::new(
        shape,
        synthetic::uniform(name, SEED, n)
            .iter()
            .map(|v| v * scale)
            .collect(),
    )
}

/// Queries from tapnet's (t, y, x) rows (fixtures store them so).
pub(super) fn queries_from_tyx(rows: &[f32]) -> Vec<Query> {
    rows.chunks(3)
        .map(|c| {
            assert_eq!(c[0].fract(), 0.0, "frame index {}", c[0]);
            Query {
                frame: c[0] as usize,
                y: c[1],
                x: c[2],
            }
        })
        .collect()
}
