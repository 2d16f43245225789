//! The tracker against tapnet's torch outputs on fixtures.

use super::*;
use splatting_tapir::track::PointTracker;

/// Feature grids and query features against tapnet's torch port, relative to
/// the largest reference value. Measured worst (lavapipe): 6.35e-6 with the
/// CPU kernels, 7.07e-6 with a GPU's (tiled matmul); was 1e-4.
const GRID_TOL: f32 = 3e-5;

#[test]
fn feature_grids_and_query_features_match_tapnet() {
    let dir = tempfile::tempdir().unwrap();
    // TAPIR at 256x256 on all six frames (and the queries on them);
    // BootsTAPIR (extra convs) at its native 192x320 size, the first frame
    // and its four queries. A frame costs tens of GFLOP, so BootsTAPIR's
    // other frames are left to the tracker parity tests.
    for (name, variant, folder, frames, resolution, level) in [
        (
            "tapir_256x256",
            TapirVariant::Tapir,
            "orbit_256x256",
            6,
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
        // With a GPU's kernels on lavapipe (CI's second pass) the tiled
        // matmul takes about a minute a frame of TAPIR here (2.4 of
        // BootsTAPIR's); the backbone runs each frame alone, so one frame
        // carries every kernel of the six (frame 0 holds 5 of
        // tapir_256x256's queries, the assert below needs 4). BootsTAPIR's
        // frame adds only its extra blocks (layer norm, GELU-tanh, biased
        // 3x3 convolutions), which ops:: and Depth-Anything's 518x518 case
        // run with a GPU's kernels in the same pass: it is left to the
        // first.
        let gpu_kernels = ctx().kernel_class() != ctx().adapter_class();
        if gpu_kernels && variant == TapirVariant::BootsTapir {
            eprintln!("{name}: with the adapter's own kernels only (see above)");
            continue;
        }
        let frames = if gpu_kernels { 1 } else { frames };
        let config = TapirConfig::new(variant, Temporal::Offline);
        let path = dir.path().join(format!("{name}.safetensors"));
        synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
        let weights = Weights::open(&path).unwrap();
        let backbone = Backbone::load(ctx(), &weights, &config).unwrap();
        let clip = video(folder, frames);
        let grids = backbone
            .forward(
                ctx(),
                &clip.to_gpu(ctx()).unwrap(),
                resolution,
                FrameResize::Torch,
            )
            .unwrap();
        let fx = fixture(name);
        for (grid, got) in [("lowres", &grids.lowres), ("hires", &grids.hires)] {
            let got = HostTensor::from_gpu(ctx(), got).unwrap();
            let want = read(&fx, &format!("{grid}_sub.{level}"));
            assert_close(&sub4(&got), &want, GRID_TOL, &format!("{name} {grid} grid"));
            // Every channel of every computed frame at the corners (where
            // padding shows), the centre and two inner cells.
            let want = read(&fx, &format!("{grid}_cells.{level}"));
            let (h, w, c) = (got.shape[1], got.shape[2], got.shape[3]);
            let (ys, xs) = (
                [0, 0, h - 1, h - 1, h / 2, h / 3, 1],
                [0, w - 1, 0, w - 1, w / 2, 2 * w / 3, 1],
            );
            let mut mine = Vec::new();
            for f in 0..frames {
                for (&y, &x) in ys.iter().zip(&xs) {
                    let at = ((f * h + y) * w + x) * c;
                    mine.extend_from_slice(&got.data[at..at + c]);
                }
            }
            let theirs = &want.data[..frames * 7 * c];
            assert_close(
                &HostTensor::new(&[frames, 7, c], mine),
                &HostTensor::new(&[frames, 7, c], theirs.to_vec()),
                GRID_TOL,
                &format!("{name} {grid} grid, all channels"),
            );
        }
        {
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
            for (key, got) in [
                (format!("query_lowres.{level}"), lo),
                (format!("query_hires.{level}"), hi),
            ] {
                let all = read(&fx, &key);
                let c = all.shape[2];
                let want: Vec<f32> = rows
                    .iter()
                    .flat_map(|&i| all.data[i * c..(i + 1) * c].to_vec())
                    .collect();
                let want = HostTensor::new(&[1, rows.len(), c], want);
                let got = HostTensor::from_gpu(ctx(), &got).unwrap();
                assert_close(&got, &want, GRID_TOL, &format!("{name} {key}"));
            }
        }
    }
}

/// The defaults with tapnet torch's frame resize, as the torch fixtures
/// were made.
fn torch_resize() -> TrackOptions {
    TrackOptions {
        resize: FrameResize::Torch,
        ..TrackOptions::default()
    }
}

/// The whole tracker against tapnet: the cost-volume estimate, every
/// refinement iteration and the outputs, each within about 5x the error
/// measured on lavapipe (2026-12-24, worst over iterations and fixtures):
/// tracks 3.05e-5 px against tapnet's torch port (bound 1.5e-4) and
/// 3.05e-4 px against its JAX model (1.5e-3; JAX's resize and float order
/// differ more), occlusion and expected-distance logits 1.9e-5 (1e-4).
fn tracker_parity(name: &str, variant: TapirVariant, options: TrackOptions) -> Vec<Tracks> {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(name);
    let path = dir.path().join("model.safetensors");
    write_checkpoint(
        &path,
        &TapirConfig::new(variant, Temporal::Offline),
        &m.init,
    );
    let mut model = Tapir::load(ctx(), &path, Some(variant), Temporal::Offline).unwrap();
    model.config_mut().softmax_temperature = m.softmax_temperature;
    let video = clip(&m.frames);
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let queries = queries_from_tyx(&q.data);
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
        let track_bound = if name.starts_with("jax_") {
            1.5e-3
        } else {
            1.5e-4
        };
        assert!(
            t <= track_bound && o <= 1e-4 && e <= 1e-4,
            "{name} {prefix}{suffix}: tracks {t:.2e} px (bound {track_bound:.1e}), \
             occlusion {o:.2e}, expected_dist {e:.2e} (bound 1e-4)"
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
    tracker_parity("tapir_256x256", TapirVariant::Tapir, torch_resize());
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
            ..torch_resize()
        },
    );
    // The default conventions off square are checked against tapnet's JAX
    // model (tapir_follows_a_pan_as_tapnet_jax_does); the torch model with
    // its x normalisation corrected (`tapir_192x320_raster`) is left to the
    // binding-limit test below.
}

#[test]
fn bootstapir_matches_tapnet() {
    // Square, where tapnet's torch port and JAX agree; BootsTAPIR off square
    // is checked against the JAX model, and the torch conventions off square
    // by TAPIR above (the feature grids of `bootstapir_192x320` are checked
    // in feature_grids_and_query_features_match_tapnet).
    tracker_parity(
        "bootstapir_256x256",
        TapirVariant::BootsTapir,
        TrackOptions {
            sampling: PatchSampling::TorchHeightOnly,
            ..torch_resize()
        },
    );
}

#[test]
fn tapir_follows_a_pan_as_tapnet_jax_does() {
    // tapnet's JAX model (the checkpoints' own code) on a non-square video
    // panned by whole feature cells, with weights under which its tracks
    // follow the pan (tools/tapir_jax_fixtures.py): the default conventions
    // (raster patch sampling, antialiased resize) against it at 1.5e-3 px, and
    // the reference checked to track (the standard seeded weights leave
    // almost every track in one corner), so the parity is about motion.
    for (name, variant) in [
        ("jax_tapir_192x320", TapirVariant::Tapir),
        ("jax_bootstapir_192x320", TapirVariant::BootsTapir),
    ] {
        assert_eq!(
            TapirConfig::new(variant, Temporal::Offline).softmax_temperature,
            meta(name).softmax_temperature,
            "{name}: the default temperature is the JAX config's"
        );
        tracker_parity(name, variant, TrackOptions::default());
        let fx = fixture(name);
        let q = read(&fx, "query_points").data;
        let tracks = read(&fx, "tracks").data;
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join(format!("tests/fixtures/tapir/{name}.json")),
            )
            .unwrap(),
        )
        .unwrap();
        let pan: Vec<f32> = serde_json::from_value(json["pan_px_per_frame"].clone()).unwrap();
        let video = clip(&meta(name).frames);
        let size = (video.size().height as f32, video.size().width as f32);
        let frames = video.len();
        assert_eq!(tracks.len(), q.len() / 3 * frames * 2);
        let (mut scored, mut near) = (0, 0);
        for (i, query) in q.chunks(3).enumerate() {
            for t in 0..frames {
                let dt = t as f32 - query[0];
                let (x, y) = (query[2] - dt * pan[1], query[1] - dt * pan[0]);
                let inside = (0.0..=size.1 - 1.0).contains(&x) && (0.0..=size.0 - 1.0).contains(&y);
                if dt == 0.0 || !inside {
                    continue;
                }
                let k = (i * frames + t) * 2;
                scored += 1;
                near += usize::from((tracks[k] - x).hypot(tracks[k + 1] - y) < 8.0);
            }
        }
        eprintln!("{name}: {near} of {scored} reference tracks within 8 px of the pan");
        assert!(
            scored >= 40 && near * 10 >= scored * 7,
            "{name}: the reference does not follow the pan"
        );
    }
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
    // The features the engine asks for, as an embedding application should:
    // without subgroups the matmul takes llvmpipe's slow fallback, and this
    // test took 225 s where the limit alone costs nothing.
    let features = splatting_tapir::gpu::OptionalFeatures::from_features(adapter.features());
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("small bindings"),
        required_features: features.to_features(),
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
        &TapirConfig::new(TapirVariant::Tapir, Temporal::Offline).tensors(),
        SEED,
    )
    .unwrap();
    let model = Tapir::load(&small, &path, None, Temporal::Offline).unwrap();
    let video = clip(&meta(name).frames);
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let queries = queries_from_tyx(&q.data);
    let tracker = Tracker::new(&small, &model, video.len(), video.size(), torch_resize()).unwrap();
    // The limit, not an option, splits the grids: one frame per slab.
    assert!(
        tracker.slab_frames().iter().all(|&f| f == 1) && video.len() > 1,
        "slabs of {:?} frames of {}",
        tracker.slab_frames(),
        video.len()
    );
    let got = tracker.track(&small, &video, &queries).unwrap();
    let d = max_diff(&got.tracks, &read(&fx, "tracks").data);
    let o = max_diff(&got.occlusion, &read(&fx, "occlusion").data);
    eprintln!("{name} under 8 MiB bindings: tracks {d:.2e} px, occlusion {o:.2e}");
    // tracker_parity's bounds: the splits change no result.
    assert!(
        d <= 1.5e-4,
        "tracks {d:.2e} px off under an 8 MiB binding limit"
    );
    assert!(
        o <= 1e-4,
        "occlusion {o:.2e} off under an 8 MiB binding limit"
    );
}
