//! `splatting-tapir run` through the binary on a small synthetic room: every
//! output is written, the poses match the ground truth, the certificate is
//! reported, and a second run reuses the finished stages.

use splatting_tapir::geometry::Trajectory;
use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};

#[test]
fn run_until_poses_writes_every_output_and_reuses_its_stages() {
    let dir = tempfile::tempdir().unwrap();
    let options = SynthOptions {
        scene: SceneKind::TexturedRoom,
        frames: 16,
        width: 160,
        height: 120,
        distortion: false,
        corrupt_depth: false,
    };
    let data = write_sequence(&dir.path().join("room"), &options)
        .unwrap()
        .root;
    let out = dir.path().join("out");
    let run = || {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args([
                "run",
                data.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--until",
                "poses",
                "--points",
                "400",
            ])
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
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
