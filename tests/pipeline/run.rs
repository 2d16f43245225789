//! `splatting-tapir run` through the binary on a small synthetic room: every
//! output is written, the poses match the ground truth, the certificate is
//! reported, and a second run reuses the finished stages.

use std::path::Path;

use splatting_tapir::datasets::TumDataset;
use splatting_tapir::eval::{absolute_error, Alignment};
use splatting_tapir::geometry::Trajectory;

#[test]
fn run_until_poses_writes_every_output_and_reuses_its_stages() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 16, (160, 120), false).root;
    let out = dir.path().join("out");
    let args = [
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "400",
    ];
    let run = || run_bin(&args).0;
    let first = run();
    assert!(first.contains("certificate"), "{first}");
    for f in [
        "report.json",
        "trajectory.txt",
        "points.ply",
        "transforms.json",
        "sparse/0/images.txt",
        "sparse/0/cameras.txt",
        "trajectory.eval.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["posed_frames"], 16);
    let ate = report["ate_percent_of_path"].as_f64().unwrap();
    assert!(ate < 1.0, "ATE {ate} % of the path");
    assert!(report["lift"]["kept"].as_u64().unwrap() > 1000);
    assert_eq!(report["reused"]["tracks"], false);
    // The COLMAP model carries its observations, as COLMAP's own do: every
    // kept keypoint is its point's projection within 4 px (COLMAP's filter),
    // in COLMAP's pixel convention, and each point's track names them back.
    let model = splatting_tapir::export::ColmapModel::read(&out.join("sparse/0")).unwrap();
    let camera = model.cameras[0].1;
    let mut observations = 0;
    let mut errors = vec![0.0f64; model.points.len()];
    for image in &model.images {
        let w2c = image.pose.rotation.transpose();
        for (idx, &(x, y, id)) in image.points2d.iter().enumerate() {
            let p = &model.points[id as usize - 1];
            assert_eq!(p.id, id as u64);
            assert!(p.track.contains(&(image.id, idx as u32)));
            let px = camera
                .project(w2c * (p.position - image.pose.translation))
                .unwrap();
            let e = px.distance(glam::DVec2::new(x - 0.5, y - 0.5));
            assert!(
                e <= 4.0,
                "{}: keypoint {idx} is {e} px from its point",
                image.name
            );
            errors[id as usize - 1] += e;
            observations += 1;
        }
    }
    // Each point's error is the mean over its keypoints read back with
    // COLMAP's half-pixel convention (mutation: keypoints written without
    // the half pixel fail here).
    for (p, e) in model.points.iter().zip(&errors) {
        if !p.track.is_empty() {
            let mean = e / p.track.len() as f64;
            assert!(
                (p.error - mean).abs() < 1e-9,
                "point {}: {} against {mean}",
                p.id,
                p.error
            );
        }
    }
    let tracks: usize = model.points.iter().map(|p| p.track.len()).sum();
    assert_eq!(tracks, observations);
    assert!(observations > 2000, "{observations} observations");
    // The estimate is a TUM trajectory with the dataset's timestamps.
    let est = Trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    let gt = Trajectory::read_tum(data.join("groundtruth.txt")).unwrap();
    assert_eq!(est.len(), 16);
    assert_eq!(est.associate(&gt, 0.001).0.len(), 16);
    // A second run reuses the tracks and gives the same trajectory.
    run();
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(again["reused"]["tracks"], true);
    assert_eq!(
        Trajectory::read_tum(out.join("trajectory.txt")).unwrap(),
        est
    );
    // Output inside the input is refused before any work.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args([
            "run",
            data.to_str().unwrap(),
            "--out",
            data.join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("overlaps the input"), "{stderr}");
    assert!(
        !data.join("x").exists(),
        "nothing is created for a refused run"
    );
}

/// `run ARGS…`, whatever its outcome.
pub(super) fn run_output(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .arg("run")
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap()
}

pub(super) fn run_bin(args: &[&str]) -> (String, String) {
    let o = run_output(args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

pub(super) fn read_report(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// `--intrinsics` for a synthetic room: its camera as the TUM reader sees it.
pub(super) fn intrinsics_arg(data: &Path) -> String {
    let c = TumDataset::open(data).unwrap().camera;
    format!("{},{},{},{}", c.fx, c.fy, c.cx, c.cy)
}

/// ATE in % of the path of `out`'s trajectory, aligned (Sim(3)) to `data`'s
/// ground truth in frame order, for an input without timestamps of its
/// own: checks there are `frames` poses stamped index / `fps`.
pub(super) fn ate_in_frame_order(data: &Path, out: &Path, frames: usize, fps: f64) -> f64 {
    let est = Trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    assert_eq!(est.len(), frames);
    for (i, t) in est.timestamps.iter().enumerate() {
        assert!((t - i as f64 / fps).abs() < 1e-9, "frame {i} at {t}");
    }
    let mut gt = Trajectory::read_tum(data.join("groundtruth.txt")).unwrap();
    gt.timestamps = est.timestamps.clone();
    let ape = absolute_error(&gt, &est, Alignment::Sim3).unwrap();
    let path: f64 = gt
        .poses
        .windows(2)
        .map(|w| (w[1].translation - w[0].translation).length())
        .sum();
    100.0 * ape.translation_stats.rmse / path
}

/// A plain folder of frames with the intrinsics given and a folder of depth
/// maps, tracked in linked chunks, gives the ground truth's poses (the
/// folder has no ground truth: the test aligns them itself).
#[test]
fn frames_with_given_intrinsics_and_a_depth_folder_track_in_linked_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 16, (160, 120), false).root;
    let out = dir.path().join("out");
    let (stdout, stderr) = run_bin(&[
        data.join("rgb").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--intrinsics",
        &intrinsics_arg(&data),
        "--depth",
        data.join("depth").to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "400",
        "--chunk",
        "6",
        "--chunk-overlap",
        "2",
        "--query-every",
        "3",
        "--noise-bound",
        "0.01",
    ]);
    assert!(stderr.contains("intrinsics: --intrinsics"), "{stderr}");
    assert!(stderr.contains("metric maps from"), "{stderr}");
    let report = read_report(&out);
    // A bound given is used as it is.
    assert_eq!(report["gnc"]["noise_bound"], 0.01, "{report}");
    assert_eq!(report["gnc"]["estimated"], false, "{report}");
    // [0, 6), [4, 10), [8, 14), [12, 16).
    assert_eq!(report["tracks"]["chunks"], 4, "{report}");
    assert!(
        report["poses"].is_null(),
        "no ground truth, no errors: {report}"
    );
    assert!(!stdout.contains("ATE"), "{stdout}");
    // Some track runs through all four chunks under one id.
    let ids = |c: usize| -> std::collections::HashSet<u32> {
        let p = out.join(format!("stages/tracks/chunk-{c:04}/ids.npy"));
        let (_, v) = splatting_tapir::npy::decode_f32(&std::fs::read(p).unwrap()).unwrap();
        v.into_iter().map(|i| i as u32).collect()
    };
    let through = ids(0)
        .intersection(&ids(3))
        .copied()
        .collect::<std::collections::HashSet<_>>();
    assert!(
        !through.is_empty(),
        "no track linked from the first chunk to the last"
    );
    // Timestamps are frame index / 30 fps; aligned to the ground truth in
    // frame order, the poses are within 1 % of the path.
    let ate = ate_in_frame_order(&data, &out, 16, 30.0);
    assert!(ate < 1.0, "ATE {ate} % of the path");
    // Without --intrinsics the camera is guessed, with a warning.
    let out2 = dir.path().join("guessed");
    let (_, stderr) = run_bin(&[
        data.join("rgb").to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
        "--depth",
        data.join("depth").to_str().unwrap(),
        "--until",
        "tracks",
        "--points",
        "100",
    ]);
    assert!(stderr.contains("no intrinsics given"), "{stderr}");
    assert_eq!(read_report(&out2)["sources"]["intrinsics"], "guessed");
}

/// On a TUM sequence with exact depth the global solve beats the chain of
/// pairwise alignments, both reported; frames no track reaches are left
/// unposed and named, the rest posed.
#[test]
fn the_global_solve_beats_the_chain_and_unreachable_frames_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 24, (160, 120), false).root;
    let out = dir.path().join("out");
    run_bin(&[
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "600",
    ]);
    let report = read_report(&out);
    let global = report["poses"]["ate_rmse_m"].as_f64().unwrap();
    let chain = report["chain_baseline"]["ate_rmse_m"].as_f64().unwrap();
    assert!(global < chain, "global ATE {global} m, chain {chain} m");
    // No --noise-bound: GNC's bound is estimated, under the sensor's 1 cm.
    let gnc = &report["gnc"];
    let bound = gnc["noise_bound"].as_f64().unwrap();
    assert_eq!(gnc["estimated"], true, "{report}");
    assert!((0.001..=0.01).contains(&bound), "{report}");
    assert!(gnc["inliers"].as_u64().unwrap() < gnc["correspondences"].as_u64().unwrap());
    // The last three frames blank: no track reaches them.
    let mut rgb: Vec<_> = std::fs::read_dir(data.join("rgb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    rgb.sort();
    for p in &rgb[21..] {
        image::RgbImage::new(160, 120).save(p).unwrap();
    }
    let (_, stderr) = run_bin(&[
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "600",
    ]);
    assert!(
        stderr.contains("3 frame(s) share too few tracks with the rest and are not posed"),
        "{stderr}"
    );
    let report = read_report(&out);
    assert_eq!(report["posed_frames"], 21);
    assert_eq!(report["reused"]["tracks"], false, "new frames, new tracks");
}

/// Depth corrupted as a learned model's (per-frame scale, smooth bias,
/// noise): SIM-Sync alone is off by percent of the path, the bundle
/// adjustment on the tracks' reprojection error (on by default for
/// non-sensor depth) brings it under 1 %.
#[test]
fn bundle_adjustment_recovers_the_poses_from_corrupted_depth() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 20, (160, 120), true).root;
    let out = dir.path().join("out");
    let (_, stderr) = run_bin(&[
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--depth",
        data.join("depth_corrupted").to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "600",
    ]);
    assert!(stderr.contains("bundle adjustment"), "{stderr}");
    let report = read_report(&out);
    let refined = report["poses"]["ate_percent_of_path"].as_f64().unwrap();
    let simsync = report["simsync_before_refinement"]["ate_percent_of_path"]
        .as_f64()
        .unwrap();
    assert!(refined < 1.0, "refined ATE {refined} % of the path");
    assert!(
        refined < simsync / 3.0,
        "refined {refined} %, SIM-Sync alone {simsync} %"
    );
    let r = &report["refinement"];
    assert!(r["rms_px_after"].as_f64().unwrap() < 1.0, "{r}");
}

/// A KITTI odometry layout (`sequences/00` with `calib.txt`, `times.txt`,
/// `image_2/`; `poses/00.txt`) is read as such: its intrinsics, timestamps
/// and ground truth (for the report only), with depth from a folder.
#[test]
fn a_kitti_sequence_is_read_with_its_calibration_times_and_poses() {
    let dir = tempfile::tempdir().unwrap();
    let synth = crate::common::textured_room(&dir.path().join("room"), 12, (160, 120), false);
    let root = dir.path().join("kitti");
    let seq = root.join("sequences/00");
    let (images, depth) = (seq.join("image_2"), dir.path().join("depth"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(root.join("poses")).unwrap();
    std::fs::create_dir_all(&depth).unwrap();
    let mut rgb: Vec<_> = std::fs::read_dir(synth.root.join("rgb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    rgb.sort();
    let mut times = String::new();
    for (i, p) in rgb.iter().enumerate() {
        std::fs::copy(p, images.join(format!("{i:06}.png"))).unwrap();
        let name = p.file_name().unwrap();
        std::fs::copy(
            synth.root.join("depth").join(name),
            depth.join(format!("{i:06}.png")),
        )
        .unwrap();
        times.push_str(&format!("{:e}\n", 0.1 * i as f64));
    }
    std::fs::write(seq.join("times.txt"), times).unwrap();
    let c = synth.camera;
    let p = format!("{} 0 {} 0 0 {} {} 0 0 0 1 0", c.fx, c.cx, c.fy, c.cy);
    std::fs::write(
        seq.join("calib.txt"),
        format!("P0: {p}\nP1: {p}\nP2: {p}\nP3: {p}\n"),
    )
    .unwrap();
    synth
        .trajectory
        .write_kitti(root.join("poses/00.txt"))
        .unwrap();
    let out = dir.path().join("out");
    let (stdout, stderr) = run_bin(&[
        seq.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "400",
    ]);
    assert!(stderr.contains("KITTI sequence"), "{stderr}");
    assert!(stderr.contains("intrinsics: calib.txt"), "{stderr}");
    assert!(
        stdout.contains("ATE"),
        "ground truth from poses/00.txt: {stdout}"
    );
    let report = read_report(&out);
    assert!(
        report["ate_percent_of_path"].as_f64().unwrap() < 1.0,
        "{report}"
    );
    let est = Trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    assert!(
        (est.timestamps[11] - 1.1).abs() < 1e-9,
        "times.txt's timestamps"
    );
}

/// A video (encoded by the real ffmpeg, lossy H.264 as users' videos are)
/// with the intrinsics given and a depth folder keyed by the video's frame
/// stems: decoded, tracked and posed; timestamps are frame index / the
/// video's frame rate.
#[test]
fn a_video_is_decoded_tracked_and_posed() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 12, (160, 120), false).root;
    let video = dir.path().join("room.mp4");
    let o = std::process::Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-framerate",
            "25",
            "-pattern_type",
            "glob",
            "-i",
        ])
        .arg(data.join("rgb/*.png"))
        .args(["-c:v", "libx264", "-crf", "12", "-pix_fmt", "yuv420p"])
        .arg(&video)
        .output()
        .expect("ffmpeg (the CI installs it)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The depth maps under the video's frame stems, in the dataset's order.
    let depth = dir.path().join("depth");
    std::fs::create_dir_all(&depth).unwrap();
    let frames = TumDataset::open(&data).unwrap().frames;
    assert_eq!(frames.len(), 12);
    for (i, f) in frames.iter().enumerate() {
        let (_, map) = f.depth.as_ref().expect("the room has depth");
        std::fs::copy(map, depth.join(format!("frame_{i:06}.png"))).unwrap();
    }
    let out = dir.path().join("out");
    let (_, stderr) = run_bin(&[
        video.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--intrinsics",
        &intrinsics_arg(&data),
        "--depth",
        depth.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "400",
        "--noise-bound",
        "0.01",
    ]);
    let report = read_report(&out);
    let input = report["sources"]["input"].as_str().unwrap();
    assert!(input.starts_with("video "), "{report}");
    assert_eq!(report["posed_frames"], 12, "{stderr}");
    let ate = ate_in_frame_order(&data, &out, 12, 25.0);
    assert!(ate < 2.0, "ATE {ate} % of the path from the video");
    // The decoded frames wait on disk, one PNG per frame under its stem, and
    // are what the COLMAP model's images are (the stages read them from there
    // instead of holding the video in memory).
    for i in [0, 11] {
        let spilled = image::open(out.join(format!("stages/frames/frame_{i:06}.png")))
            .unwrap()
            .to_rgb8();
        let exported = image::open(out.join(format!("images/frame_{i:06}.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!(spilled.dimensions(), (160, 120));
        assert_eq!(spilled, exported, "frame {i}");
    }
    assert!(!out.join("stages/frames/frame_000012.png").exists());
}

/// Large frames are tracked at a working resolution and the tracks scaled
/// back to the frames' pixels: a 320x240 room tracked at 160x120 is posed
/// near the truth (the camera, depth and exports stay at 320x240). Tracks
/// left at half scale, or moved by half a pixel, would lift every point
/// wrong. The half resolution costs precision on frames this small (TAP-Vid
/// position accuracy under 1 px: 0.52 at 320x240, 0.38 tracked at 160x120;
/// a 160x120 rendering of the room itself poses at 0.35 %).
#[test]
fn large_frames_are_tracked_at_a_working_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 16, (320, 240), false).root;
    let run = |side: &str| {
        let out = dir.path().join(format!("out-{side}"));
        let (_, stderr) = run_bin(&[
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--until",
            "poses",
            "--points",
            "400",
            "--track-max-side",
            side,
        ]);
        let report = read_report(&out);
        assert_eq!(report["posed_frames"], 16, "{report}");
        assert_eq!(report["camera"]["width"], 320, "{report}");
        (stderr, report["ate_percent_of_path"].as_f64().unwrap())
    };
    let (stderr, working) = run("160");
    assert!(
        stderr.contains("320x240 frames tracked at 160x120"),
        "{stderr}"
    );
    let (stderr, native) = run("0");
    assert!(!stderr.contains("tracked at"), "{stderr}");
    eprintln!("ATE % of the path: tracked at 160x120 {working}, at 320x240 {native}");
    // Measured (2026-12-23): 1.18 % tracked at 160x120, 0.090 % at
    // 320x240; the bounds are 3x.
    assert!(working < 3.5, "tracked at 160x120: ATE {working} %");
    assert!(native < 0.27, "tracked at 320x240: ATE {native} %");
}
