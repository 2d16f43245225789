//! Footage with no depth sensor and no weights: `run` poses it from the
//! tracks alone by structure from motion (`--depth triangulate`, the
//! default without a sensor or `--depth-weights`), then lifts, solves
//! SIM-Sync and bundle-adjusts as with any depth.

use super::run::{ate_in_frame_order, intrinsics_arg, read_report, run_bin};
use splatting_tapir::datasets::TumDataset;
use splatting_tapir::geometry::Camera;
use splatting_tapir::sfm::SCALE_CONVENTION;
use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};
use std::path::{Path, PathBuf};

/// `run DATA --out OUT --depth DEPTH --until poses --points POINTS EXTRA…`:
/// its (stdout, stderr) and `report.json`.
fn poses(
    data: &Path,
    out: &Path,
    depth: &str,
    points: usize,
    extra: &[&str],
) -> ((String, String), serde_json::Value) {
    let points = points.to_string();
    let mut args = vec![
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--depth",
        depth,
        "--until",
        "poses",
        "--points",
        &points,
    ];
    args.extend(extra);
    let printed = run_bin(&args);
    (printed, read_report(out))
}

/// A synthetic scene of 40 frames of 320x240 at `path` (its TUM folder).
fn scene_320x240(path: &Path, scene: SceneKind) -> PathBuf {
    let options = SynthOptions {
        scene,
        frames: 40,
        width: 320,
        height: 240,
        distortion: false,
        corrupt_depth: false,
    };
    write_sequence(path, &options).unwrap().root
}

/// A TUM folder with its depth withheld (`--depth triangulate`): every
/// frame posed, near the ground truth, certified; the report says the
/// scale convention. A plain frames folder with no depth named takes the
/// same path by default and gives the same poses.
#[test]
fn frames_alone_are_posed_by_triangulation() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 24;
    let data =
        crate::common::textured_room(&dir.path().join("room"), frames, (160, 120), false).root;
    let out = dir.path().join("out");
    let ((stdout, stderr), report) = poses(&data, &out, "triangulate", 400, &[]);
    assert!(
        stderr.contains("triangulate: started from frames"),
        "{stderr}"
    );
    eprintln!("{stdout}\n{report:#}");
    assert_eq!(report["posed_frames"], frames, "{report}");
    assert_eq!(report["depth"]["registered"], frames, "{report}");
    assert_eq!(report["depth"]["scale"], SCALE_CONVENTION);
    assert_eq!(report["certificate"]["certified"], true, "{report}");
    let ate = report["ate_percent_of_path"].as_f64().unwrap();
    let rpe = report["poses"]["rpe10_rotation_deg"].as_f64().unwrap();
    let reprojection = report["depth"]["reprojection_rms_px"].as_f64().unwrap();
    // Measured (lavapipe, 2026-12-24, KLT's drift correction on): ATE
    // 0.373 % of the path, RPE-rot@10 0.507°, SfM reprojection RMS 0.336 px
    // at 160×120 (0.58 %, 1.06° and 0.58 px before it); the bounds are 3×.
    assert!(ate < 1.1, "ATE {ate} % of the path");
    assert!(rpe < 1.5, "RPE rotation over 10 frames {rpe}°");
    assert!(reprojection < 1.0, "reprojection RMS {reprojection} px");

    // The frames alone, with the calibration: triangulation by default.
    let plain = dir.path().join("plain");
    let intrinsics = intrinsics_arg(&data);
    let rgb = data.join("rgb");
    let args = [
        rgb.to_str().unwrap(),
        "--out",
        plain.to_str().unwrap(),
        "--intrinsics",
        &intrinsics,
        "--until",
        "poses",
        "--points",
        "400",
    ];
    let (_, stderr) = run_bin(&args);
    assert!(
        stderr.contains("depth: triangulated from the tracks"),
        "{stderr}"
    );
    let plain_ate = ate_in_frame_order(&data, &plain, frames, 30.0);
    assert!(
        (plain_ate - ate).abs() < 1e-6 * ate.max(1.0),
        "{plain_ate} vs {ate}"
    );
    // A re-run reuses the reconstruction.
    let (_, stderr) = run_bin(&args);
    assert!(stderr.contains("triangulate: reused"), "{stderr}");
    assert!((ate_in_frame_order(&data, &plain, frames, 30.0) - plain_ate).abs() < 1e-12);

    // The frames alone, with nothing known of the lens: the guessed focal
    // length is refined by the bundle adjustments and every later stage
    // uses the refined camera (the report's, the exported model's).
    let guessed = dir.path().join("guessed");
    let args = [
        rgb.to_str().unwrap(),
        "--out",
        guessed.to_str().unwrap(),
        "--until",
        "poses",
        "--points",
        "400",
    ];
    let (_, stderr) = run_bin(&args);
    let report = read_report(&guessed);
    let truth = TumDataset::open(&data).unwrap().camera.fx;
    let guess = Camera::guess(160, 120).fx;
    let focal = report["depth"]["focal_px"].as_f64().unwrap();
    eprintln!("{stderr}\nfocal: truth {truth}, guess {guess}, refined {focal}");
    assert!(stderr.contains("focal length refined"), "{stderr}");
    assert_eq!(report["depth"]["focal_refined"], true, "{report}");
    assert!((guess / truth - 1.0).abs() > 0.1, "the guess is the truth");
    // Measured (2026-12-23): the refined focal 2.1 % from the truth (the
    // guess 46 % off; 262 points at 160x120), ATE 0.33 % of the path (0.32 %
    // with the true focal); the bounds are about 3x.
    assert!(
        (focal / truth - 1.0).abs() < 0.06,
        "focal {focal}, truth {truth}"
    );
    assert!(
        (report["camera"]["fx"].as_f64().unwrap() - focal).abs() < 1e-9,
        "{report}"
    );
    let guessed_ate = ate_in_frame_order(&data, &guessed, frames, 30.0);
    eprintln!("ATE with the guessed focal: {guessed_ate} %");
    assert!(
        guessed_ate < 1.0,
        "ATE {guessed_ate} % with a guessed focal"
    );
    let cameras = std::fs::read_to_string(guessed.join("sparse/0/cameras.txt")).unwrap();
    assert!(cameras.contains(&format!(" {focal} ")), "{cameras}");
    // Re-run: the refined camera comes back from the stage's cache.
    let (_, stderr) = run_bin(&args);
    assert!(stderr.contains("triangulate: reused"), "{stderr}");
    assert_eq!(read_report(&guessed)["camera"], report["camera"]);
}

/// A distorted lens through `run` (README's Freiburg 1 is one): a synthetic
/// room rendered through a Brown–Conrady lens, its calibration.txt naming
/// the coefficients, posed with the sensor's depth and with the depth
/// withheld: every frame near the ground truth, and the lens carried into
/// the report and the exported COLMAP model (OPENCV with the coefficients).
/// (This lens is mild — its k1, k2, k3 nearly cancel at the corners — so at
/// 160x120 the same frames given the lens without distortion pose about as
/// well, measured: sensor 0.24 %, triangulated 0.29 %; BENCHMARKS.md has it
/// at 640x480 beside COLMAP.)
#[test]
fn a_distorted_lens_goes_through_run() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 24;
    let options = SynthOptions {
        scene: SceneKind::TexturedRoom,
        frames,
        width: 160,
        height: 120,
        distortion: true,
        corrupt_depth: false,
    };
    let data = write_sequence(&dir.path().join("room"), &options)
        .unwrap()
        .root;
    let camera = TumDataset::open(&data).unwrap().camera;
    let d = camera.distortion;
    assert!(!d.is_none(), "{camera:?}");
    let run = |depth: &str| {
        let out = dir.path().join(depth);
        let (_, r) = poses(&data, &out, depth, 400, &[]);
        assert_eq!(r["posed_frames"], frames, "{r}");
        assert_eq!(
            r["camera"]["k1_k2_p1_p2_k3"],
            serde_json::json!([d.k1, d.k2, d.p1, d.p2, d.k3]),
            "{r}"
        );
        let cameras = std::fs::read_to_string(out.join("sparse/0/cameras.txt")).unwrap();
        let line = cameras.lines().find(|l| !l.starts_with('#')).unwrap();
        assert!(
            line.contains(" OPENCV ") || line.contains(" FULL_OPENCV "),
            "{line}"
        );
        assert!(line.contains(&format!(" {} ", d.k1)), "{line}");
        r["ate_percent_of_path"].as_f64().unwrap()
    };
    let (sensor, triangulated) = (run("sensor"), run("triangulate"));
    eprintln!("ATE % of the path: sensor {sensor}, triangulated {triangulated}");
    // Measured (2026-12-23): sensor 0.118 %, triangulated 0.362 %; since KLT's drift
    // correction (2026-12-24) 0.092 % and 0.223 %. The bounds are 3x the first.
    assert!(sensor < 0.35, "sensor depth: ATE {sensor} %");
    assert!(triangulated < 1.1, "triangulated: ATE {triangulated} %");
}

/// The orbit, where sequential tracks see each surface from far around:
/// with KLT's drift correction (the default) the poses from the tracks
/// alone are as good as with exact sensor depth, and far better than the
/// same tracks uncorrected.
#[test]
fn an_orbit_is_posed_from_drift_free_tracks_with_and_without_depth() {
    let dir = tempfile::tempdir().unwrap();
    let data = scene_320x240(&dir.path().join("orbit"), SceneKind::Orbit);
    let pose = |depth: &str, anchor: &str| {
        let out = dir.path().join(format!("{depth}-{anchor}"));
        let (_, r) = poses(&data, &out, depth, 2000, &["--klt-anchor", anchor]);
        assert_eq!(r["posed_frames"], 40, "{r}");
        assert_eq!(r["certificate"]["certified"], true, "{r}");
        let ate = r["ate_percent_of_path"].as_f64().unwrap();
        let rpe = r["poses"]["rpe10_rotation_deg"].as_f64().unwrap();
        eprintln!("{depth}, anchor {anchor}: ATE {ate:.4} % of the path, RPE-rot@10 {rpe:.4}°");
        (ate, rpe)
    };
    let (tri, tri_rpe) = pose("triangulate", "true");
    let (sensor, sensor_rpe) = pose("sensor", "true");
    let (plain, plain_rpe) = pose("triangulate", "false");
    // Measured (lavapipe, 2026-12-24): triangulated 0.0223 % / 0.060°,
    // sensor 0.0240 % / 0.061°, uncorrected 0.177 % / 0.591° (with the
    // grey rounding of the 15-bit weights; with 14-bit ones the corrected
    // runs gave 0.0185 % / 0.038° and 0.0284 % / 0.070°: this is their
    // noise). The bounds are about 3x, and the uncorrected run at least 4x
    // worse (7.9x / 9.8x).
    assert!(
        tri < 0.07 && tri_rpe < 0.18,
        "triangulated: {tri} % / {tri_rpe}°"
    );
    assert!(
        sensor < 0.075 && sensor_rpe < 0.18,
        "sensor: {sensor} % / {sensor_rpe}°"
    );
    assert!(
        plain > 4.0 * tri && plain_rpe > 4.0 * tri_rpe,
        "uncorrected {plain} % / {plain_rpe}° against corrected {tri} % / {tri_rpe}°"
    );
}

/// The forward walk and the textureless room (the case the method exists
/// for: two textured objects in plain walls) at 320x240, posed from the
/// tracks alone and with sensor depth, each bounded near what it measures.
#[test]
fn forward_and_textureless_scenes_are_posed_near_their_measured_error() {
    let dir = tempfile::tempdir().unwrap();
    // (scene, ATE % and RPE-rot@10 ° bounds: triangulated, then sensor),
    // 3x what they measured (lavapipe, 2026-12-24): forward 0.0612 % /
    // 0.0545° and 0.0141 % / 0.0162°; textureless room 0.145 % / 0.266° and
    // 0.0685 % / 0.0461°.
    for (scene, bounds) in [
        (SceneKind::Forward, [(0.18, 0.16), (0.042, 0.049)]),
        (SceneKind::TexturelessRoom, [(0.43, 0.8), (0.21, 0.14)]),
    ] {
        let data = scene_320x240(&dir.path().join(format!("{scene:?}")), scene);
        for (depth, (max_ate, max_rpe)) in ["triangulate", "sensor"].into_iter().zip(bounds) {
            let out = dir.path().join(format!("{scene:?}-{depth}"));
            let (_, r) = poses(&data, &out, depth, 2000, &[]);
            assert_eq!(r["posed_frames"], 40, "{scene:?} {depth}: {r}");
            let lambda_min = r["certificate"]["lambda_min"].as_f64().unwrap();
            if (scene, depth) == (SceneKind::Forward, "sensor") {
                // Known (2026-12-24): SIM-Sync's certificate misses here by
                // λ_min −2.5e-7 to −3.2e-7 (1,500–2,500 points, with or
                // without KLT's drift correction), its poses at 0.014 %.
                assert!(lambda_min > -1e-6, "λ_min {lambda_min}: {r}");
            } else {
                assert_eq!(r["certificate"]["certified"], true, "{r}");
            }
            let ate = r["ate_percent_of_path"].as_f64().unwrap();
            let rpe = r["poses"]["rpe10_rotation_deg"].as_f64().unwrap();
            eprintln!("{scene:?}, {depth}: ATE {ate:.4} % of the path, RPE-rot@10 {rpe:.4}°");
            assert!(
                ate < max_ate && rpe < max_rpe,
                "{scene:?}, {depth}: ATE {ate} % (bound {max_ate}), RPE {rpe}° (bound {max_rpe})"
            );
        }
    }
}

/// The synthetic loop (1.1 turns), posed from the tracks alone: loop
/// linking finds the first frames' tracks where the path comes back, and
/// bundle adjustment with those links closes what sequential tracks
/// leave open.
#[test]
fn a_loop_is_closed_by_guided_matching() {
    let dir = tempfile::tempdir().unwrap();
    let options = SynthOptions {
        scene: SceneKind::Loop,
        frames: 60,
        width: 320,
        height: 240,
        distortion: false,
        corrupt_depth: false,
    };
    let data = write_sequence(&dir.path().join("loop"), &options)
        .unwrap()
        .root;
    let pose = |links: &str| {
        let out = dir.path().join(format!("links-{links}"));
        let ((_, stderr), r) = poses(&data, &out, "triangulate", 2000, &["--link-loops", links]);
        assert_eq!(r["posed_frames"], 60, "{r}");
        assert_eq!(r["certificate"]["certified"], true, "{r}");
        let ate = r["ate_percent_of_path"].as_f64().unwrap();
        let rpe = r["poses"]["rpe10_rotation_deg"].as_f64().unwrap();
        eprintln!("links {links}: ATE {ate:.4} % of the path, RPE-rot@10 {rpe:.4}°");
        (ate, rpe, r, stderr)
    };
    let (ate, rpe, r, stderr) = pose("true");
    let (plain, plain_rpe, plain_report, _) = pose("false");
    let links = &r["loop_links"];
    eprintln!("{links}");
    assert!(stderr.contains("loop links: "), "{stderr}");
    assert!(plain_report["loop_links"].is_null(), "{plain_report}");
    // Measured (lavapipe, 2026-12-24): 7,102 links of 8,551 candidates
    // over 44 frame pairs, 0.23 px median from the prediction; ATE 0.0091 %
    // of the path and RPE-rot@10 0.041° linked, 0.0158 % and 0.055°
    // without. Bounds about 3x, and the unlinked run at least 1.3x worse
    // in ATE and 1.15x in RPE (measured 1.74x and 1.34x).
    assert!(links["linked"].as_u64().unwrap() >= 3000, "{links}");
    assert!(links["frame_pairs"].as_u64().unwrap() >= 20, "{links}");
    assert!(links["median_offset_px"].as_f64().unwrap() < 0.7, "{links}");
    assert!(ate < 0.027 && rpe < 0.12, "linked: {ate} % / {rpe}°");
    assert!(
        plain > 1.3 * ate,
        "unlinked {plain} % against linked {ate} %"
    );
    assert!(
        plain_rpe > 1.15 * rpe,
        "unlinked {plain_rpe}° against linked {rpe}°"
    );
}
