//! The causal online tracker against tapnet's live loop.

use super::*;

#[test]
fn online_bootstapir_matches_tapnets_live_loop() {
    let name = "causal_bootstapir_192x320";
    let dir = tempfile::tempdir().unwrap();
    let m = meta(name);
    let config = TapirConfig::new(TapirVariant::BootsTapir, Temporal::Causal);
    let path = dir.path().join("causal.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
    let video = clip(&m.frames);
    let offline = Tapir::load(ctx(), &path, None, Temporal::Offline).unwrap();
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
    let mut model = Tapir::load(
        ctx(),
        &path,
        Some(TapirVariant::BootsTapir),
        Temporal::Causal,
    )
    .unwrap();
    // The torch port's temperature, as the fixture was made.
    model.config_mut().softmax_temperature = m.softmax_temperature;
    let fx = fixture(name);
    let q = read(&fx, "query_points");
    let points: Vec<[f32; 2]> = q.data.chunks(3).map(|c| [c[1], c[2]]).collect();
    let options = TrackOptions {
        sampling: PatchSampling::TorchHeightOnly,
        resize: FrameResize::Torch,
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
    // causal window is 3); a frame costs two BootsTAPIR backbones (its two
    // resolutions), the first none: it is the query frame, whose grids the
    // tracker kept.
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
        // Measured worst over the four frames (lavapipe): tracks 2.29e-5 px,
        // occlusion 1.53e-5, expected_dist 1.43e-5; bounds ~5x that, the
        // offline tracker's (was 0.05 px and 1e-2).
        assert!(
            d.0 <= 1.5e-4 && d.1 <= 1e-4 && d.2 <= 1e-4,
            "frame {f}: tracks {:.2e} px (bound 1.5e-4), occlusion {:.2e}, expected_dist {:.2e} \
             (bound 1e-4)",
            d.0,
            d.1,
            d.2
        );
    }
    assert_eq!(online.frames_seen(), 4);
}

/// A query replaced mid-stream (tapnet's live demo adding a clicked point)
/// tracks as a fresh tracker started on that frame does, and the other
/// tracks are untouched.
#[test]
fn online_queries_replaced_mid_stream_start_afresh() {
    let dir = tempfile::tempdir().unwrap();
    let config = TapirConfig::new(TapirVariant::BootsTapir, Temporal::Causal);
    let path = dir.path().join("causal.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(), SEED).unwrap();
    let mut model = Tapir::load(
        ctx(),
        &path,
        Some(TapirVariant::BootsTapir),
        Temporal::Causal,
    )
    .unwrap();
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
    // Measured 0 and 0: the same arithmetic either way (was 1e-3 and 1e-4).
    assert!(
        d <= 1e-6,
        "replaced query differs from a fresh start by {d}"
    );
    assert!(u <= 1e-6, "other tracks moved by {u}");
    // Sanity: the replaced track really is a different point than before.
    assert!(max_diff(&a.tracks[6..8], &c.tracks[6..8]) > 1.0);
}
