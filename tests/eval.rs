//! Trajectory I/O and metrics against evo's own numbers (fixtures written by
//! tools/evo_fixtures.py with evo 1.31.0).

use std::path::Path;

use splatting_tapir::eval::{absolute_error, align, relative_error, Alignment, ErrorStats};
use splatting_tapir::geometry::Trajectory;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/eval")
        .join(name)
}

fn evo_stats() -> Vec<(String, [f64; 7])> {
    let text = std::fs::read_to_string(fixture("evo_stats.txt")).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut f = l.split_whitespace();
            let key = f.next().unwrap().to_string();
            let v: Vec<f64> = f.map(|x| x.parse().unwrap()).collect();
            (key, v.try_into().unwrap())
        })
        .collect()
}

fn as_array(s: &ErrorStats) -> [f64; 7] {
    [s.rmse, s.mean, s.median, s.std, s.min, s.max, s.sse]
}

#[test]
fn ape_and_rpe_match_evo() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let est = Trajectory::read_tum(fixture("est.tum")).unwrap();
    assert_eq!(gt.len(), 60);
    let expected = evo_stats();
    assert_eq!(expected.len(), 18);
    for (key, want) in expected {
        let parts: Vec<&str> = key.split('_').collect();
        let alignment = match parts[1] {
            "none" => Alignment::None,
            "se3" => Alignment::Se3,
            _ => Alignment::Sim3,
        };
        let aligned = align(&gt, &est, alignment).unwrap();
        let errors = match parts[0] {
            "ape" => absolute_error(&gt, &est, alignment).unwrap(),
            "rpe1" => relative_error(&gt, &aligned, 1).unwrap(),
            _ => relative_error(&gt, &aligned, 4).unwrap(),
        };
        let got = if parts[2] == "trans" {
            as_array(&errors.translation_stats)
        } else {
            as_array(&errors.rotation_stats)
        };
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= 1e-6 * w.abs().max(1.0),
                "{key}: got {got:?}, evo {want:?}"
            );
        }
    }
}

#[test]
fn sim3_alignment_recovers_an_exact_similarity() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let r = glam::DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 0.9);
    let moved = Trajectory {
        timestamps: gt.timestamps.clone(),
        poses: gt
            .poses
            .iter()
            .map(|p| splatting_tapir::geometry::Pose {
                rotation: r * p.rotation,
                translation: 0.4 * (r * p.translation) + glam::DVec3::new(1.0, 2.0, 3.0),
            })
            .collect(),
    };
    let e = absolute_error(&gt, &moved, Alignment::Sim3).unwrap();
    assert!(
        e.translation_stats.max < 1e-9 && e.rotation_stats.max < 1e-6,
        "{e:?}"
    );
    assert!(
        absolute_error(&gt, &moved, Alignment::Se3)
            .unwrap()
            .translation_stats
            .rmse
            > 0.1
    );
}

#[test]
fn tum_round_trip_and_atomic_write() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.tum");
    gt.write_tum(&path).unwrap();
    let back = Trajectory::read_tum(&path).unwrap();
    assert_eq!(back.timestamps, gt.timestamps);
    for (a, b) in back.poses.iter().zip(&gt.poses) {
        assert!((a.translation - b.translation).length() < 1e-12);
        assert!(a.relative_to(b).angle_deg() < 1e-9);
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "temporary file left behind");
}

#[test]
fn malformed_tum_lines_name_the_line() {
    let p = Path::new("traj.txt");
    let cases = [
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", ":2:", "7 fields"),
        ("# c\n1 0 0 x 0 0 0 1\n", ":2:", "'x' is not a number"),
        ("1 0 0 0 0 0 0 0\n", ":1:", "zero quaternion"),
        ("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", ":2:", "not after"),
        ("1 0 0 nan 0 0 0 1\n", ":1:", "non-finite"),
    ];
    for (text, line, what) in cases {
        let e = Trajectory::parse_tum(text, p).unwrap_err().to_string();
        assert!(
            e.contains(line) && e.contains(what) && e.contains("traj.txt"),
            "{e}"
        );
    }
    let e = Trajectory::read_tum("/nonexistent/traj.tum")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/traj.tum"), "{e}");
}

#[test]
fn length_mismatch_is_an_error() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let mut short = gt.clone();
    short.poses.pop();
    short.timestamps.pop();
    assert!(absolute_error(&gt, &short, Alignment::None)
        .unwrap_err()
        .to_string()
        .contains("associate"));
}

#[test]
fn kitti_round_trip_and_errors() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("00.txt");
    gt.write_kitti(&path).unwrap();
    let back = Trajectory::read_any(&path).unwrap();
    assert_eq!(back.len(), gt.len());
    assert_eq!(back.timestamps[3], 3.0);
    for (a, b) in back.poses.iter().zip(&gt.poses) {
        assert!((a.translation - b.translation).length() < 1e-12);
        assert!(a.relative_to(b).angle_deg() < 1e-9);
    }
    let e = Trajectory::parse_kitti("1 0 0 0 0 1 0 0 0 0 1\n", Path::new("00.txt")).unwrap_err();
    assert!(
        e.to_string().contains("00.txt:1") && e.to_string().contains("11 fields"),
        "{e}"
    );
}

#[test]
fn eval_command_prints_the_table_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("report.json");
    let png = dir.path().join("figure.png");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args(["eval", "--gt"])
        .arg(fixture("gt.tum"))
        .arg("--est")
        .arg(fixture("est.tum"))
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("ATE translation") && stdout.contains("RPE rotation"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let evo_sim3 = evo_stats()
        .into_iter()
        .find(|(k, _)| k == "ape_sim3_trans")
        .unwrap()
        .1;
    let rmse = report["ate_translation"]["rmse"].as_f64().unwrap();
    assert!(
        (rmse - evo_sim3[0]).abs() < 1e-9,
        "{rmse} vs evo {}",
        evo_sim3[0]
    );
    // The figure: both paths (dark, blue) and the error curve (red) are drawn.
    let figure = image::open(&png).unwrap().into_rgb8();
    assert_eq!(figure.dimensions(), (1400, 640));
    let count = |want: [u8; 3]| figure.pixels().filter(|p| p.0 == want).count();
    for colour in [[40, 40, 40], [30, 110, 220], [210, 50, 40]] {
        assert!(count(colour) > 500, "{colour:?}: {}", count(colour));
    }
}

#[test]
fn impossible_rpe_deltas_are_errors_not_perfect_scores() {
    let gt = Trajectory::read_tum(fixture("gt.tum")).unwrap();
    let n = gt.len();
    for delta in [0, n, n + 5] {
        let e = relative_error(&gt, &gt, delta).unwrap_err().to_string();
        assert!(
            e.contains(&format!("over {delta} frames")) && e.contains(&format!("there are {n}")),
            "{e}"
        );
    }
    // The largest possible delta gives exactly one pair.
    assert_eq!(
        relative_error(&gt, &gt, n - 1).unwrap().translation.len(),
        1
    );
    // Through the command: a non-zero exit naming the option's range, no report.
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args(["eval", "--gt", fixture("gt.tum").to_str().unwrap(), "--est"])
        .arg(fixture("est.tum"))
        .args(["--delta", "0", "--json", json.to_str().unwrap(), "--plot"])
        .arg(dir.path().join("p.png"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("use a delta from 1 to"));
    assert!(!json.exists());
}

#[test]
fn a_closed_pipe_ends_commands_quietly_after_their_files_are_written() {
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let (json, png) = (dir.path().join("r.json"), dir.path().join("p.png"));
    // `eval ... | head -0`: stdout is closed before the command prints.
    let mut child = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args(["eval", "--gt", fixture("gt.tum").to_str().unwrap(), "--est"])
        .arg(fixture("est.tum"))
        .args([
            "--json",
            json.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_ne!(out.status.code(), Some(101), "a panic's exit code");
    assert!(
        json.exists() && png.exists(),
        "the files come before the printing"
    );
}

/// Issue 17, defect 5: fewer than 3 poses is named as such, not as a
/// timestamp problem to fix with --max-diff.
#[test]
fn too_few_poses_say_how_many_are_needed() {
    let dir = tempfile::tempdir().unwrap();
    let two = dir.path().join("two.tum");
    std::fs::write(&two, "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n").unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args(["eval", "--gt"])
        .arg(fixture("gt.tum"))
        .arg("--est")
        .arg(&two)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("two.tum: 2 poses") && err.contains("at least 3") && !err.contains("max-diff"),
        "{err}"
    );
}
