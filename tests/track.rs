//! TAPIR / BootsTAPIR checkpoints against tapnet's torch state_dict
//! (tensor lists written by tools/tapir_fixtures.py).

use std::path::Path;

use splatting_tapir::gpu::{synthetic, Tensor, WeightError, Weights};
use splatting_tapir::ops::HostTensor;
use splatting_tapir::track::cost_volume::{CostVolumeHead, SoftArgmax};
use splatting_tapir::track::refine::{MixerInput, TemporalMix, TemporalWeights, TrackState};
use splatting_tapir::track::{
    default_resolutions, read_queries, Backbone, Clip, Observation, OnlineTracker, PatchSampling,
    QuerySpec, Tapir, TapirConfig, TapirVariant, TrackError, TrackOptions, Tracker, Tracks,
    VisibleTracks,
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

/// Deterministic values in [-1, 1) for kernel tests.
fn noise(name: &str, shape: &[usize], scale: f32) -> HostTensor {
    let n = shape.iter().product();
    HostTensor::new(
        shape,
        synthetic::uniform(name, SEED, n)
            .iter()
            .map(|v| v * scale)
            .collect(),
    )
}

#[test]
fn soft_argmax_matches_its_reference() {
    let (n, f, total) = (3, 4, 6);
    let heat = noise("heat", &[n, f, 32, 32], 0.3);
    // Query 1 sits on frame 2 (= frame0 + 1): its point there is the query.
    let queries = HostTensor::new(
        &[n, 3],
        vec![0.0, 10.0, 20.0, 2.4, 100.0, 50.0, 5.0, 1.0, 2.0],
    );
    let op = SoftArgmax {
        temperature: 20.0,
        threshold: 5.0,
        scale: (8.0, 8.0),
    };
    let mut want = HostTensor::new(&[n, total, 2], vec![0.0; n * total * 2]);
    op.reference(&heat, &queries, &mut want, 1);
    // Start the GPU side from other values: every written frame must change.
    let got_t = Tensor::full(ctx(), &[n, total, 2], -1.0).unwrap();
    op.forward(
        ctx(),
        &heat.to_gpu(ctx()).unwrap(),
        &queries.to_gpu(ctx()).unwrap(),
        &got_t,
        1,
    )
    .unwrap();
    let got_h = HostTensor::from_gpu(ctx(), &got_t).unwrap();
    for q in 0..n {
        for t in 0..total {
            let i = 2 * (q * total + t);
            let (g, w) = (&got_h.data[i..i + 2], &want.data[i..i + 2]);
            if (1..1 + f).contains(&t) {
                assert!(
                    (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
                    "q{q} t{t}: {g:?} vs {w:?}"
                );
            } else {
                assert_eq!(g, [-1.0, -1.0], "frame {t} is outside the pass");
            }
        }
    }
    assert_eq!(
        &got_h.data[2 * (total + 2)..2 * (total + 2) + 2],
        [50.0, 100.0],
        "query frame"
    );
}

#[test]
fn mixer_input_matches_its_reference() {
    let (n, f, total) = (3, 2, 4);
    let grids = [
        noise("g0", &[f, 16, 24, 128], 0.2),
        noise("g1", &[f, 8, 12, 256], 0.2),
        noise("g2", &[f, 4, 6, 256], 0.2),
    ];
    // Positions (initial-resolution pixels) spread beyond the grid so the
    // zero padding is exercised.
    let pos = HostTensor::new(
        &[n, total, 2],
        synthetic::uniform("pos", SEED, n * total * 2)
            .iter()
            .map(|v| 128.0 + v * 150.0)
            .collect(),
    );
    let logits = noise("logits", &[n, total, 2], 3.0);
    let feat = noise("feat", &[n, total, 384], 0.1);
    for sampling in [PatchSampling::Raster, PatchSampling::TorchHeightOnly] {
        let op = MixerInput {
            patch: 7,
            initial: (256, 256),
            sampling,
        };
        let width = op.width(3);
        let mut want = HostTensor::new(&[n, total, width], vec![0.0; n * total * width]);
        let host: Vec<&HostTensor> = grids.iter().collect();
        op.reference(&pos, &logits, &feat, &host, 1, &mut want);
        let state = TrackState {
            pos: pos.to_gpu(ctx()).unwrap(),
            logits: logits.to_gpu(ctx()).unwrap(),
            feat: feat.to_gpu(ctx()).unwrap(),
        };
        let gpu: Vec<Tensor> = grids.iter().map(|g| g.to_gpu(ctx()).unwrap()).collect();
        let out = Tensor::zeros(ctx(), &[n, total, width]).unwrap();
        op.forward(ctx(), &state, &gpu.iter().collect::<Vec<_>>(), 1, &out)
            .unwrap();
        let got = HostTensor::from_gpu(ctx(), &out).unwrap();
        assert_close(&got, &want, 1e-5, &format!("mixer input {sampling:?}"));
        let corr = &want.data[(total + 1) * width + 388..(total + 2) * width];
        assert!(corr.contains(&0.0) && corr.iter().any(|&v| v != 0.0));
    }
}

#[test]
fn temporal_mix_matches_its_reference() {
    let (n, t, c) = (3, 7, 8);
    let x = noise("x", &[n, t, c], 1.0);
    let normed = noise("normed", &[n, t, c], 1.0);
    let w: Vec<HostTensor> = [
        ("w", vec![4 * c, 1, 3]),
        ("b", vec![4 * c]),
        ("w1", vec![4 * c, 1, 3]),
        ("b1", vec![4 * c]),
    ]
    .iter()
    .map(|(k, s)| noise(k, s, 0.5))
    .collect();
    let gw: Vec<Tensor> = w.iter().map(|h| h.to_gpu(ctx()).unwrap()).collect();
    let weights = TemporalWeights::new(gw[0].clone(), gw[1].clone(), gw[2].clone(), gw[3].clone());
    let mut outs = Vec::new();
    for causal in [false, true] {
        let op = TemporalMix { causal };
        let want = op.reference(&normed, &x, [&w[0], &w[1], &w[2], &w[3]]);
        let got = op
            .forward(
                ctx(),
                &normed.to_gpu(ctx()).unwrap(),
                &x.to_gpu(ctx()).unwrap(),
                &weights,
            )
            .unwrap();
        assert_close(
            &HostTensor::from_gpu(ctx(), &got).unwrap(),
            &want,
            1e-5,
            &format!("causal {causal}"),
        );
        outs.push(want);
    }
    // Causal output at frame 0 ignores later frames: changing frame 6 leaves frames 0..5 alone.
    let mut later = normed.clone();
    for v in &mut later.data[(t - 1) * c..t * c] {
        *v += 1.0;
    }
    let moved = TemporalMix { causal: true }.reference(&later, &x, [&w[0], &w[1], &w[2], &w[3]]);
    assert_eq!(moved.data[..(t - 1) * c], outs[1].data[..(t - 1) * c]);
    assert_ne!(outs[0].data, outs[1].data);
}

#[test]
fn queries_are_seeded_in_range_and_spread() {
    let size = (120, 200);
    for spec in [
        QuerySpec::Uniform {
            count: 500,
            seed: 3,
        },
        QuerySpec::JitteredGrid {
            count: 500,
            seed: 3,
        },
    ] {
        let q = spec.generate(7, size);
        assert_eq!(q.len(), 500);
        assert_eq!(q, spec.generate(7, size), "same seed, same points");
        assert!(q.iter().all(|&[t, y, x]| t.fract() == 0.0
            && (0.0..7.0).contains(&t)
            && (0.0..120.0).contains(&y)
            && (0.0..200.0).contains(&x)));
        // Every frame gets queries, and the image is covered: no empty 4x4 block.
        for f in 0..7 {
            assert!(q.iter().any(|p| p[0] == f as f32), "{spec:?} frame {f}");
        }
        let mut blocks = [0usize; 16];
        for &[_, y, x] in &q {
            blocks[(y / 30.0) as usize * 4 + (x / 50.0) as usize] += 1;
        }
        assert!(blocks.iter().all(|&b| b > 10), "{spec:?} {blocks:?}");
    }
    let grid = QuerySpec::JitteredGrid { count: 70, seed: 1 }.generate(7, size);
    let on0: Vec<_> = grid.iter().filter(|p| p[0] == 0.0).collect();
    assert_eq!(on0.len(), 10, "grid queries spread evenly over frames");
    assert_ne!(
        grid,
        QuerySpec::JitteredGrid { count: 70, seed: 2 }.generate(7, size)
    );
}

#[test]
fn query_files_are_read_and_bad_ones_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("q.npy");
    splatting_tapir::npy::write_f32(&good, &[2, 3], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    assert_eq!(
        read_queries(&good).unwrap(),
        vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    );
    let bad = dir.path().join("bad.npy");
    splatting_tapir::npy::write_f32(&bad, &[3, 2], &[0.0; 6]).unwrap();
    let e = read_queries(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.npy") && e.contains("N x 3") && e.contains("[3, 2]"),
        "{e}"
    );
    let e = read_queries(&dir.path().join("missing.npy"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.npy"), "{e}");
}

#[test]
fn cleaning_keeps_visible_in_image_points_per_frame() {
    // 2 tracks x 3 frames: visible, occluded, outside the image.
    let tracks = Tracks {
        points: 2,
        frames: 3,
        tracks: vec![
            5.0, 5.0, 6.0, 6.0, 7.0, 7.0, 1.0, 1.0, 250.0, 2.0, -0.5, 3.0,
        ],
        occlusion: vec![-5.0, 5.0, -5.0, -5.0, -5.0, -5.0],
        expected_dist: vec![-5.0; 6],
    };
    assert_eq!(tracks.visible(), vec![true, false, true, true, true, true]);
    let clean = VisibleTracks::new(&tracks, (100, 200));
    let ids: Vec<Vec<usize>> = clean
        .frames
        .iter()
        .map(|f| f.iter().map(|o| o.track).collect())
        .collect();
    assert_eq!(ids, vec![vec![0, 1], vec![], vec![0]]);
    assert_eq!(
        clean.frames[2][0],
        Observation {
            track: 0,
            x: 7.0,
            y: 7.0
        }
    );
    assert_eq!(clean.len(), 3);
}

#[test]
fn default_resolutions_are_tapnets() {
    // tapnet's generate_default_resolutions for these sizes.
    assert_eq!(
        default_resolutions((256, 256), (256, 256)),
        vec![(256, 256)]
    );
    assert_eq!(
        default_resolutions((192, 320), (256, 256)),
        vec![(256, 256), (192, 320)]
    );
    assert_eq!(
        default_resolutions((480, 854), (256, 256)),
        vec![(256, 256), (344, 464), (480, 848)]
    );
    assert_eq!(
        default_resolutions((1080, 1920), (256, 256)),
        vec![(256, 256), (408, 496), (664, 976), (1080, 1920)]
    );
}

#[test]
fn track_command_writes_every_output_and_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("tapir.safetensors");
    synthetic::write_checkpoint(
        &weights,
        &TapirConfig::new(TapirVariant::Tapir, false).tensors(),
        SEED,
    )
    .unwrap();
    let frames = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tapir/orbit_256x256");
    let out = dir.path().join("out");
    let run = || {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["track", "--weights"])
            .arg(&weights)
            .args([
                "--num-points",
                "20",
                "--seed",
                "4",
                "--max-frames",
                "3",
                "--out",
            ])
            .arg(&out)
            .arg(&frames)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    run();
    let npy = |name: &str| {
        splatting_tapir::npy::decode_f32(&std::fs::read(out.join(name)).unwrap()).unwrap()
    };
    assert_eq!(npy("tracks.npy").0, vec![20, 3, 2]);
    assert_eq!(npy("occlusion.npy").0, vec![20, 3]);
    assert_eq!(npy("expected_dist.npy").0, vec![20, 3]);
    let (qs, q) = npy("queries.npy");
    assert_eq!(qs, vec![20, 3]);
    assert_eq!(
        q.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>(),
        QuerySpec::Uniform { count: 20, seed: 4 }.generate(3, (256, 256))
    );
    let visible = std::fs::read(out.join("visible.npy")).unwrap();
    assert!(String::from_utf8_lossy(&visible[..80]).contains("'descr': '|b1'"));
    for f in 0..3 {
        assert!(out.join(format!("overlay/frame_{f:06}.png")).exists());
    }
    let strip = image::open(out.join("overlay_strip.png")).unwrap();
    assert_eq!((strip.width(), strip.height()), (3 * 256 + 2 * 4, 256));
    let stamp = std::fs::metadata(out.join("tracks.npy"))
        .unwrap()
        .modified()
        .unwrap();
    assert!(run().contains("reusing"));
    assert_eq!(
        std::fs::metadata(out.join("tracks.npy"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );
}

#[test]
fn fused_cost_volume_head_matches_the_conv_references() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("head.safetensors");
    let list: Vec<(String, Vec<usize>)> = TapirConfig::new(TapirVariant::Tapir, false)
        .tensors()
        .into_iter()
        .filter(|(n, _)| n.starts_with("torch_cost_volume_track_mods"))
        .collect();
    assert_eq!(list.len(), 10);
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let head = CostVolumeHead::load(ctx(), &Weights::open(&path).unwrap()).unwrap();
    // 32x32 (the 256 grid) and a size that leaves partial tiles.
    for shape in [[5, 32, 32], [3, 20, 28]] {
        let cost = noise(&format!("cost{shape:?}"), &shape, 1.0);
        let (heat, occ) = head
            .forward_maps(ctx(), &cost.to_gpu(ctx()).unwrap())
            .unwrap();
        let (want_heat, want_occ) = head.reference(&cost);
        assert_close(
            &HostTensor::from_gpu(ctx(), &heat).unwrap(),
            &want_heat,
            1e-5,
            "heatmap",
        );
        assert_close(
            &HostTensor::from_gpu(ctx(), &occ).unwrap(),
            &want_occ,
            1e-5,
            "occlusion logits",
        );
    }
}

#[test]
fn causal_steps_equal_the_causal_convolution_over_the_sequence() {
    let (n, t, c) = (2, 5, 8);
    let x = noise("sx", &[n, t, c], 1.0);
    let normed = noise("snormed", &[n, t, c], 1.0);
    let w: Vec<HostTensor> = [
        ("sw", vec![4 * c, 1, 3]),
        ("sb", vec![4 * c]),
        ("sw1", vec![4 * c, 1, 3]),
        ("sb1", vec![4 * c]),
    ]
    .iter()
    .map(|(k, s)| noise(k, s, 0.5))
    .collect();
    let op = TemporalMix { causal: true };
    let want = op.reference(&normed, &x, [&w[0], &w[1], &w[2], &w[3]]);
    let packed = TemporalMix::pack_step_weights([&w[0].data, &w[1].data, &w[2].data, &w[3].data]);
    let packed = Tensor::from_slice(ctx(), &packed, &[4 * c, 8]).unwrap();
    let state = (
        Tensor::zeros(ctx(), &[n, 2, c]).unwrap(),
        Tensor::zeros(ctx(), &[n, 2, 4 * c]).unwrap(),
    );
    let frame = |h: &HostTensor, f: usize| {
        let v: Vec<f32> = (0..n)
            .flat_map(|s| h.data[(s * t + f) * c..(s * t + f + 1) * c].to_vec())
            .collect();
        HostTensor::new(&[n, c], v)
    };
    for f in 0..t {
        let got = op
            .forward_step(
                ctx(),
                &frame(&normed, f).to_gpu(ctx()).unwrap(),
                &frame(&x, f).to_gpu(ctx()).unwrap(),
                &packed,
                (&state.0, &state.1),
            )
            .unwrap();
        assert_close(
            &HostTensor::from_gpu(ctx(), &got).unwrap(),
            &frame(&want, f),
            1e-5,
            &format!("frame {f}"),
        );
    }
}

#[test]
fn online_bootstapir_matches_tapnets_live_loop() {
    let name = "causal_bootstapir_192x320";
    let dir = tempfile::tempdir().unwrap();
    let m = meta(name);
    let config = TapirConfig::new(TapirVariant::BootsTapir, true);
    let path = dir.path().join("causal.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
    let video = clip(&m.frames);
    let offline = Tapir::load(ctx(), &path, None, false).unwrap();
    let e = OnlineTracker::new(
        ctx(),
        &offline,
        &video.frames()[0],
        &[[1.0, 1.0]],
        &TrackOptions::default(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("causal"), "{e}");
    let model = Tapir::load(ctx(), &path, Some(TapirVariant::BootsTapir), true).unwrap();
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let points: Vec<[f32; 2]> = q.data.chunks(3).map(|c| [c[1], c[2]]).collect();
    let options = TrackOptions {
        sampling: PatchSampling::TorchHeightOnly,
        query_chunk_size: 5,
        ..TrackOptions::default()
    };
    let mut online =
        OnlineTracker::new(ctx(), &model, &video.frames()[0], &points, &options).unwrap();
    let (tracks, occ, expd) = (
        read(&fx, "tracks"),
        read(&fx, "occlusion"),
        read(&fx, "expected_dist"),
    );
    let t = video.len();
    // Four frames: by the fourth the state holds only tracked frames (the
    // causal window is 3), and each frame costs three BootsTAPIR backbones.
    for (f, frame) in video.frames().iter().enumerate().take(4) {
        let got = online.step(ctx(), frame).unwrap();
        let col = |h: &HostTensor, k: usize| -> Vec<f32> {
            (0..points.len())
                .flat_map(|p| h.data[(p * t + f) * k..(p * t + f + 1) * k].to_vec())
                .collect()
        };
        let d = (
            max_diff(&got.tracks, &col(&tracks, 2)),
            max_diff(&got.occlusion, &col(&occ, 1)),
            max_diff(&got.expected_dist, &col(&expd, 1)),
        );
        eprintln!(
            "online frame {f}: tracks {:.2e} px, occlusion {:.2e}, expected_dist {:.2e}",
            d.0, d.1, d.2
        );
        assert!(d.0 <= 0.05 && d.1 <= 1e-2 && d.2 <= 1e-2, "frame {f}");
    }
    assert_eq!(online.frames_seen(), 4);
}

/// A query replaced mid-stream (tapnet's live demo adding a clicked point)
/// tracks as a fresh tracker started on that frame does, and the other
/// tracks are untouched.
#[test]
fn online_queries_replaced_mid_stream_start_afresh() {
    let dir = tempfile::tempdir().unwrap();
    let config = TapirConfig::new(TapirVariant::BootsTapir, true);
    let path = dir.path().join("causal.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
    let mut model = Tapir::load(ctx(), &path, Some(TapirVariant::BootsTapir), true).unwrap();
    // Networks at 64x64 (one backbone per frame): this compares the tracker
    // with itself, tapnet parity is the test above.
    model.config_mut().initial_resolution = (64, 64);
    let video = clip("orbit_256x256");
    let frames = video.frames();
    let points = [
        [40.0, 50.0],
        [128.0, 128.0],
        [200.0, 30.0],
        [90.0, 210.0],
        [150.0, 170.0],
    ];
    let new_point = [60.5, 140.25];
    // Chunks of 2: the replaced track 3 is the second row of the second chunk.
    let options = TrackOptions {
        query_chunk_size: 2,
        refinement_resolutions: Some(vec![(64, 64)]),
        ..TrackOptions::default()
    };
    let mut replaced = OnlineTracker::new(ctx(), &model, &frames[0], &points, &options).unwrap();
    let mut kept = OnlineTracker::new(ctx(), &model, &frames[0], &points, &options).unwrap();
    replaced.step(ctx(), &frames[0]).unwrap();
    kept.step(ctx(), &frames[0]).unwrap();
    let e = replaced
        .replace_queries(ctx(), &frames[1], &[(5, new_point)])
        .unwrap_err();
    assert!(e.to_string().contains("query 5 does not exist"), "{e}");
    replaced
        .replace_queries(ctx(), &frames[1], &[(3, new_point)])
        .unwrap();
    let a = replaced.step(ctx(), &frames[1]).unwrap();
    let c = kept.step(ctx(), &frames[1]).unwrap();
    let mut fresh = OnlineTracker::new(ctx(), &model, &frames[1], &[new_point], &options).unwrap();
    let b = fresh.step(ctx(), &frames[1]).unwrap();
    let d = max_diff(&a.tracks[6..8], &b.tracks)
        .max(max_diff(&a.occlusion[3..4], &b.occlusion))
        .max(max_diff(&a.expected_dist[3..4], &b.expected_dist));
    let others = [0, 1, 2, 4];
    let pick = |v: &[f32], k: usize| -> Vec<f32> {
        others
            .iter()
            .flat_map(|&p| v[p * k..(p + 1) * k].to_vec())
            .collect()
    };
    let u = max_diff(&pick(&a.tracks, 2), &pick(&c.tracks, 2))
        .max(max_diff(&pick(&a.occlusion, 1), &pick(&c.occlusion, 1)));
    eprintln!("replaced query vs fresh tracker {d:.2e}; other tracks vs unreplaced {u:.2e}");
    assert!(
        d <= 1e-3,
        "replaced query differs from a fresh start by {d}"
    );
    assert!(u <= 1e-4, "other tracks moved by {u}");
    // Sanity: the replaced track really is a different point than before.
    assert!(max_diff(&a.tracks[6..8], &c.tracks[6..8]) > 1.0);
}

#[test]
fn tracker_plans_within_a_small_binding_limit_on_an_embedded_device() {
    // An application's device allowing only 8 MiB per storage binding (64x
    // smaller than lavapipe's; 50 frames of 512x512 against 128 MiB need the
    // same splitting as these 6 frames do here): grids go in one-frame slabs
    // and every dispatch still fits, with tapnet's result unchanged.
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = wgpu::Backends::PRIMARY;
    let instance = wgpu::Instance::new(desc);
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .expect("an adapter (install mesa-vulkan-drivers for lavapipe)");
    let limits = wgpu::Limits {
        max_storage_buffer_binding_size: 8 << 20,
        ..adapter.limits()
    };
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("small bindings"),
        required_limits: limits,
        ..Default::default()
    }))
    .expect("device");
    let small = splatting_tapir::gpu::GpuContext::from_device(device, queue);
    assert_eq!(small.max_binding_bytes(), 8 << 20);
    let name = "tapir_192x320_raster";
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tapir.safetensors");
    synthetic::write_checkpoint(
        &path,
        &TapirConfig::new(TapirVariant::Tapir, false).tensors(),
        SEED,
    )
    .unwrap();
    let model = Tapir::load(&small, &path, None, false).unwrap();
    let video = clip(&meta(name).frames);
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let queries: Vec<[f32; 3]> = q.data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let tracker = Tracker::new(
        &small,
        &model,
        video.len(),
        video.size(),
        TrackOptions::default(),
    )
    .unwrap();
    let got = tracker.track(&small, &video, &queries).unwrap();
    let d = max_diff(&got.tracks, &read(&fx, "tracks").data);
    assert!(d <= 0.05, "tracks {d} px off under an 8 MiB binding limit");
    assert!(max_diff(&got.occlusion, &read(&fx, "occlusion").data) <= 1e-2);
}
