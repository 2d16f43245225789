//! The `track` command end to end.

use super::*;
use splatting_tapir::track::PointTracker;

/// An offline TAPIR checkpoint with the official names and shapes, seeded.
fn write_tapir(path: &Path, seed: u64) {
    synthetic::write_checkpoint(
        path,
        &TapirConfig::new(TapirVariant::Tapir, Temporal::Offline).tensors(),
        seed,
    )
    .unwrap();
}

#[test]
fn track_command_writes_every_output_and_reuses_them() {
    // Two frames: the command runs TAPIR seven times here, each a cache
    // decision, and a third frame only made each run longer.
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("tapir.safetensors");
    write_tapir(&weights, SEED);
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
                "2",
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
    assert_eq!(npy("tracks.npy").0, vec![20, 2, 2]);
    assert_eq!(npy("occlusion.npy").0, vec![20, 2]);
    assert_eq!(npy("expected_dist.npy").0, vec![20, 2]);
    let (qs, q) = npy("queries.npy");
    assert_eq!(qs, vec![20, 3]);
    assert_eq!(
        q,
        QuerySpec::Uniform { count: 20, seed: 4 }
            .generate(2, ImageSize::new(256, 256))
            .iter()
            .flat_map(Query::tyx)
            .collect::<Vec<_>>()
    );
    let visible = std::fs::read(out.join("visible.npy")).unwrap();
    assert!(String::from_utf8_lossy(&visible[..80]).contains("'descr': '|b1'"));
    for f in 0..2 {
        assert!(out.join(format!("overlay/frame_{f:06}.png")).exists());
    }
    let strip = image::open(out.join("overlay_strip.png")).unwrap();
    assert_eq!((strip.width(), strip.height()), (2 * 256 + 4, 256));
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
    // Issue 18: the written tracks and logits are `Tracker::track`'s on the
    // same frames and queries (the command's defaults: temperature 20,
    // chunks of 64), and visible.npy is tapnet's rule on those logits.
    let first2 = Clip::new(clip("orbit_256x256").frames()[..2].to_vec()).unwrap();
    let mut model = Tapir::load(ctx(), &weights, None, Temporal::Offline).unwrap();
    model.config_mut().softmax_temperature = 20.0;
    let options = TrackOptions {
        query_chunk_size: 64,
        ..TrackOptions::default()
    };
    let tracker = Tracker::new(ctx(), &model, 2, first2.size(), options).unwrap();
    let queries = read_queries(&out.join("queries.npy")).unwrap();
    let want = tracker.track(ctx(), &first2, &queries).unwrap();
    assert_eq!(
        npy("tracks.npy").1,
        want.tracks,
        "tracks.npy vs Tracker::track"
    );
    assert_eq!(npy("occlusion.npy").1, want.occlusion);
    assert_eq!(npy("expected_dist.npy").1, want.expected_dist);
    let (_, vis) = splatting_tapir::npy::decode_bool(&visible).unwrap();
    assert_eq!(vis, want.visible(), "visible.npy vs tapnet's rule");
    // Issue 17, defect 4: a truncated output is recomputed, not an error,
    // and comes back equal.
    let tracks = std::fs::read(out.join("tracks.npy")).unwrap();
    std::fs::write(out.join("tracks.npy"), &tracks[..tracks.len() - 7]).unwrap();
    assert!(!run().contains("reusing"));
    assert_eq!(std::fs::read(out.join("tracks.npy")).unwrap(), tracks);
    // Issue 18: another --seed, another --num-points, --overwrite, or the
    // checkpoint replaced in place each recompute; the same arguments reuse.
    let again = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["track", "--weights"])
            .arg(&weights)
            .args(["--max-frames", "2", "--out"])
            .arg(&out)
            .args(extra)
            .arg(&frames)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).contains("reusing")
    };
    assert!(
        !again(&["--num-points", "20", "--seed", "5"]),
        "--seed 5 reused"
    );
    assert!(
        !again(&["--num-points", "21", "--seed", "5"]),
        "--num-points 21 reused"
    );
    assert!(
        again(&["--num-points", "21", "--seed", "5"]),
        "the same arguments recomputed"
    );
    assert!(
        !again(&["--num-points", "21", "--seed", "5", "--overwrite"]),
        "--overwrite reused"
    );
    write_tapir(&weights, SEED + 1);
    assert!(
        !again(&["--num-points", "21", "--seed", "5"]),
        "a replaced checkpoint reused"
    );
}

/// Issue 17, defects 1 and 5 for `track`: the frames folder (or one inside
/// it) as --out is refused before any work, and a run that fails before
/// writing leaves no folder behind.
#[test]
fn track_command_protects_its_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tapir/orbit_256x256");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let mut names = Vec::new();
    for e in std::fs::read_dir(&fixture).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, frames.join(p.file_name().unwrap())).unwrap();
        names.push(p.file_name().unwrap().to_owned());
    }
    let track = |out: &Path, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["track", "--method", "klt"])
            .args(extra)
            .args(if extra.contains(&"--max-frames") {
                &[][..]
            } else {
                &["--max-frames", "3"][..]
            })
            .args(
                if extra.contains(&"--queries") || extra.contains(&"--corners") {
                    &[][..]
                } else {
                    &["--corners", "20"][..]
                },
            )
            .arg("--out")
            .arg(out)
            .arg(&frames)
            .output()
            .unwrap()
    };
    for out in [frames.clone(), frames.join("tracks")] {
        let o = track(&out, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("overlaps the input"),
            "{err}"
        );
    }
    let mut now: Vec<_> = std::fs::read_dir(&frames)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    now.sort();
    names.sort();
    assert_eq!(now, names, "nothing was written among the frames");
    // Defect 5: a query off the image, or on a frame past the clip, is
    // named by its row; --max-frames 0 is an option error in words.
    let q = dir.path().join("q.npy");
    for (rows, want) in [
        (
            vec![0.0, 10.0, 10.0, 1.0, 20.0, 300.0],
            "row 1 (t 1, y 20, x 300): outside the 256x256 image",
        ),
        (vec![0.0, -1.0, 10.0], "row 0 (t 0, y -1, x 10): outside"),
        (
            vec![5.0, 10.0, 10.0],
            "row 0 (t 5, y 10, x 10): frame 5 of a 3-frame clip",
        ),
    ] {
        let n = rows.len() / 3;
        std::fs::write(&q, splatting_tapir::npy::encode_f32(&[n, 3], &rows)).unwrap();
        let o = track(
            &dir.path().join("q_out"),
            &["--queries", q.to_str().unwrap()],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{err}");
    }
    let o = track(
        &dir.path().join("q_out"),
        &["--max-frames", "0", "--corners", "5"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("--max-frames must be at least 1")
            && !err.contains("Options("),
        "{err}"
    );
    let out = dir.path().join("out");
    let missing = dir.path().join("missing.npy");
    let o = track(&out, &["--queries", missing.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("missing.npy"), "{err}");
    assert!(
        !out.exists(),
        "a failed track left an empty {}",
        out.display()
    );
}

/// Issue 18: `--variant`, `--grid` and `--torch-sampling` reach the tracker
/// through the binary. A TAPIR checkpoint is refused as BootsTAPIR and
/// accepted as TAPIR; on a non-square video the written tracks are the
/// library's with the torch port's patch sampling, which differ from the
/// default (JAX) sampling's; the queries are the jittered grid's.
#[test]
fn track_command_variant_grid_and_torch_sampling_reach_the_tracker() {
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("tapir.safetensors");
    write_tapir(&weights, SEED);
    let frames = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tapir/forward_192x320");
    let run = |out: &Path, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .env_remove("RUST_BACKTRACE")
            .args(["track", "--weights"])
            .arg(&weights)
            .args(["--max-frames", "2", "--num-points", "12", "--seed", "3"])
            .args(extra)
            .arg("--out")
            .arg(out)
            .arg(&frames)
            .output()
            .unwrap()
    };
    let o = run(&dir.path().join("refused"), &["--variant", "bootstapir"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "a TAPIR checkpoint passed as BootsTAPIR"
    );
    assert!(
        err.contains("tapir.safetensors") && err.to_lowercase().contains("bootstapir"),
        "{err}"
    );
    let out = dir.path().join("out");
    let o = run(&out, &["--variant", "tapir", "--grid", "--torch-sampling"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let clip = Clip::new(clip("forward_192x320").frames()[..2].to_vec()).unwrap();
    let queries = read_queries(&out.join("queries.npy")).unwrap();
    assert_eq!(
        queries,
        QuerySpec::JitteredGrid { count: 12, seed: 3 }.generate(2, clip.size())
    );
    let mut model = Tapir::load(ctx(), &weights, None, Temporal::Offline).unwrap();
    model.config_mut().softmax_temperature = 20.0;
    let library = |sampling: PatchSampling, resize: FrameResize| {
        let options = TrackOptions {
            query_chunk_size: 64,
            sampling,
            resize,
            ..TrackOptions::default()
        };
        let tracker = Tracker::new(ctx(), &model, 2, clip.size(), options).unwrap();
        tracker.track(ctx(), &clip, &queries).unwrap()
    };
    let written = splatting_tapir::npy::decode_f32(&std::fs::read(out.join("tracks.npy")).unwrap())
        .unwrap()
        .1;
    let torch = library(PatchSampling::TorchHeightOnly, FrameResize::Torch);
    assert_eq!(written, torch.tracks, "tracks.npy vs the torch conventions");
    let raster = library(PatchSampling::Raster, FrameResize::Jax);
    let moved = max_diff(&written, &raster.tracks);
    assert!(moved > 1e-3, "the sampling made no difference ({moved} px)");
}
