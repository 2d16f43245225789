//! TAPIR / BootsTAPIR checkpoints against tapnet's torch state_dict
//! (tensor lists written by tools/tapir_fixtures.py).

use std::path::Path;

use splatting_tapir::gpu::{synthetic, WeightError, Weights};
use splatting_tapir::ops::HostTensor;
use splatting_tapir::track::{
    Backbone, Clip, PatchSampling, Tapir, TapirConfig, TapirVariant, TrackError, TrackOptions,
    Tracker, Tracks,
};

use crate::common::{assert_close, ctx};

/// The seed of tools/tapir_fixtures.py.
const SEED: u64 = 20241215;

fn reference_list(name: &str) -> Vec<(String, Vec<usize>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(format!("{name}.tensors.json"));
    let mut v: Vec<(String, Vec<usize>)> =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v.sort();
    v
}

#[test]
fn tensor_lists_are_tapnets() {
    for (variant, fixture, params) in [
        (TapirVariant::Tapir, "tapir_256x256", 31_072_327),
        (TapirVariant::BootsTapir, "bootstapir_256x256", 54_699_335),
    ] {
        let c = TapirConfig::new(variant, false);
        let mut ours = c.tensors();
        let total: usize = ours.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
        ours.sort();
        assert_eq!(ours, reference_list(fixture), "{variant:?}");
        assert_eq!(total, params, "{variant:?} parameters");
    }
}

#[test]
fn variant_is_detected_and_mismatches_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, list: &[(String, Vec<usize>)]| {
        let path = dir.path().join(name);
        synthetic::write_checkpoint(&path, list, SEED).unwrap();
        Weights::open(&path).unwrap()
    };
    let tapir = TapirConfig::new(TapirVariant::Tapir, false).tensors();
    let w = write("tapir.safetensors", &tapir);
    let c = TapirConfig::detect(&w, None, false).unwrap();
    assert_eq!((c.variant, c.mixer_input()), (TapirVariant::Tapir, 486));
    let e = TapirConfig::detect(&w, Some(TapirVariant::BootsTapir), false).unwrap_err();
    assert!(e.to_string().contains("BootsTapir was asked for"), "{e}");

    // BootsTAPIR's mixer without its extra convs is no known variant.
    let boots = TapirConfig::new(TapirVariant::BootsTapir, true).tensors();
    let no_extra: Vec<_> = boots
        .iter()
        .filter(|(n, _)| !n.starts_with("extra_convs"))
        .cloned()
        .collect();
    let e = TapirConfig::detect(&write("mixed.safetensors", &no_extra), None, true).unwrap_err();
    assert!(
        matches!(e, TrackError::Variant { .. }) && e.to_string().contains("535"),
        "{e}"
    );

    // A renamed and a reshaped tensor are named with both shapes.
    let target = "torch_pips_mixer.blocks.7.mlp1_up.weight";
    let renamed: Vec<_> = tapir
        .iter()
        .map(|(n, s)| {
            (
                if n == target {
                    n.replace("mlp1_up", "mlp1")
                } else {
                    n.clone()
                },
                s.clone(),
            )
        })
        .collect();
    let e = TapirConfig::detect(&write("renamed.safetensors", &renamed), None, false).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, TrackError::Weights(WeightError::Missing { .. }))
            && msg.contains(target)
            && msg.contains("[2048, 1, 3]"),
        "{msg}"
    );
    let conv = "resnet_torch.block_groups.2.blocks.0.conv_0.weight";
    let reshaped: Vec<_> = tapir
        .iter()
        .map(|(n, s)| {
            (
                n.clone(),
                if n == conv {
                    vec![256, 128, 1, 1]
                } else {
                    s.clone()
                },
            )
        })
        .collect();
    let msg = TapirConfig::detect(&write("shape.safetensors", &reshaped), None, false)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains(conv) && msg.contains("[256, 128, 3, 3]") && msg.contains("[256, 128, 1, 1]"),
        "{msg}"
    );
}

/// Frames of a fixture video, `[F, 3, H, W]` in [-1, 1] as tapnet scales them.
fn video(folder: &str, frames: usize) -> HostTensor {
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
fn sub4(x: &HostTensor) -> HostTensor {
    let (h, w, c) = (x.shape[1], x.shape[2], x.shape[3]);
    let mut data = Vec::new();
    for y in (0..h).step_by(4) {
        for xx in (0..w).step_by(4) {
            data.extend_from_slice(&x.data[(y * w + xx) * c..(y * w + xx) * c + 8]);
        }
    }
    HostTensor::new(&[1, h.div_ceil(4), w.div_ceil(4), 8], data)
}

fn fixture(name: &str) -> Weights {
    Weights::open(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/tapir")
            .join(format!("{name}.safetensors")),
    )
    .unwrap()
}

fn read(w: &Weights, key: &str) -> HostTensor {
    let shape = w
        .shape_of(key)
        .unwrap_or_else(|| panic!("fixture has no {key}"));
    HostTensor::new(&shape, w.host(key, &shape).unwrap())
}

#[test]
fn feature_grids_and_query_features_match_tapnet() {
    let dir = tempfile::tempdir().unwrap();
    // TAPIR at 256x256 on two frames (and the queries on them); BootsTAPIR
    // (extra convs) at its native 192x320 size, the first frame. A frame
    // costs tens of GFLOP, so the test stays short on lavapipe.
    for (name, variant, folder, frames, resolution, level) in [
        (
            "tapir_256x256",
            TapirVariant::Tapir,
            "orbit_256x256",
            2,
            (256, 256),
            0,
        ),
        (
            "bootstapir_192x320",
            TapirVariant::BootsTapir,
            "forward_192x320",
            1,
            (192, 320),
            2,
        ),
    ] {
        let config = TapirConfig::new(variant, false);
        let path = dir.path().join(format!("{name}.safetensors"));
        synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
        let weights = Weights::open(&path).unwrap();
        let backbone = Backbone::load(ctx(), &weights, &config).unwrap();
        let clip = video(folder, frames);
        let grids = backbone
            .forward(ctx(), &clip.to_gpu(ctx()).unwrap(), resolution)
            .unwrap();
        let fx = fixture(name);
        for (grid, got) in [("lowres", &grids.lowres), ("hires", &grids.hires)] {
            let want = read(&fx, &format!("{grid}_sub.{level}"));
            let got = sub4(&HostTensor::from_gpu(ctx(), got).unwrap());
            assert_close(&got, &want, 1e-4, &format!("{name} {grid} grid"));
        }
        if frames > 1 {
            let q = read(&fx, "query_points");
            let rows: Vec<usize> = (0..q.shape[1])
                .filter(|&i| q.data[3 * i] < frames as f32)
                .collect();
            assert!(rows.len() >= 4, "queries on the computed frames");
            let queries: Vec<[f32; 3]> = rows
                .iter()
                .map(|&i| [q.data[3 * i], q.data[3 * i + 1], q.data[3 * i + 2]])
                .collect();
            let (h, w) = (clip.shape[2], clip.shape[3]);
            let (lo, hi) = grids.sample(ctx(), &queries, (h, w)).unwrap();
            for (key, got) in [("query_lowres.0", lo), ("query_hires.0", hi)] {
                let all = read(&fx, key);
                let c = all.shape[2];
                let want: Vec<f32> = rows
                    .iter()
                    .flat_map(|&i| all.data[i * c..(i + 1) * c].to_vec())
                    .collect();
                let want = HostTensor::new(&[1, rows.len(), c], want);
                let got = HostTensor::from_gpu(ctx(), &got).unwrap();
                assert_close(&got, &want, 1e-4, &format!("{name} {key}"));
            }
        }
    }
}

/// All frames of a fixture video.
fn clip(folder: &str) -> Clip {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(folder);
    let mut frames = Vec::new();
    while let Ok(img) = image::open(dir.join(format!("frame_{}.png", frames.len()))) {
        frames.push(img.to_rgb8());
    }
    Clip::new(frames).unwrap()
}

struct Meta {
    frames: String,
    resolutions: Vec<(usize, usize)>,
    softmax_temperature: f32,
}

fn meta(name: &str) -> Meta {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tapir")
        .join(format!("{name}.json"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    Meta {
        frames: v["frames"].as_str().unwrap().to_string(),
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

/// Largest |a - b|.
fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The whole tracker against tapnet: the cost-volume estimate, every
/// refinement iteration and the outputs (tracks 0.05 px, logits 1e-2).
fn tracker_parity(name: &str, variant: TapirVariant, options: TrackOptions) -> Vec<Tracks> {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(name);
    let mut config = TapirConfig::new(variant, false);
    config.softmax_temperature = m.softmax_temperature;
    let path = dir.path().join("model.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
    let model = Tapir::load(ctx(), &path, Some(variant), false).unwrap();
    let video = clip(&m.frames);
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let queries: Vec<[f32; 3]> = q.data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let tracker = Tracker::new(ctx(), &model, video.len(), video.size(), options).unwrap();
    assert_eq!(
        tracker.resolutions(),
        m.resolutions.as_slice(),
        "{name} resolutions"
    );
    let all = tracker.track_iterations(ctx(), &video, &queries).unwrap();
    let check = |got: &Tracks, prefix: &str, suffix: &str| {
        let t = max_diff(
            &got.tracks,
            &read(&fx, &format!("{prefix}tracks{suffix}")).data,
        );
        let o = max_diff(
            &got.occlusion,
            &read(&fx, &format!("{prefix}occlusion{suffix}")).data,
        );
        let e = max_diff(
            &got.expected_dist,
            &read(&fx, &format!("{prefix}expected_dist{suffix}")).data,
        );
        eprintln!(
            "{name} {prefix}{suffix}: tracks {t:.2e} px, occlusion {o:.2e}, expected_dist {e:.2e}"
        );
        assert!(
            t <= 0.05 && o <= 1e-2 && e <= 1e-2,
            "{name} {prefix}{suffix}"
        );
    };
    let (last, iterations) = all.split_last().unwrap();
    for (i, it) in iterations[..iterations.len() - 1].iter().enumerate() {
        check(it, "unrefined_", &format!(".{i}"));
    }
    check(last, "", "");
    all
}

#[test]
fn tapir_matches_tapnet_at_256() {
    tracker_parity(
        "tapir_256x256",
        TapirVariant::Tapir,
        TrackOptions::default(),
    );
}

#[test]
fn tapir_matches_tapnet_off_square_in_chunks_and_slabs() {
    // torch's patch sampling, 16 queries in chunks of 7 (the last one short)
    // and grids in slabs of 4 frames: every split must leave the result as
    // the reference computed it in one piece.
    tracker_parity(
        "tapir_192x320",
        TapirVariant::Tapir,
        TrackOptions {
            query_chunk_size: 7,
            max_slab_frames: Some(4),
            sampling: PatchSampling::TorchHeightOnly,
            ..TrackOptions::default()
        },
    );
    // The default raster sampling against the torch model with its x
    // normalisation corrected.
    tracker_parity(
        "tapir_192x320_raster",
        TapirVariant::Tapir,
        TrackOptions::default(),
    );
}

#[test]
fn bootstapir_matches_tapnet() {
    for name in ["bootstapir_256x256", "bootstapir_192x320"] {
        tracker_parity(
            name,
            TapirVariant::BootsTapir,
            TrackOptions {
                sampling: PatchSampling::TorchHeightOnly,
                ..TrackOptions::default()
            },
        );
    }
}
