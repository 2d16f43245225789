//! Subcommands through the binary (issue 18), each with its output checked:
//! `info`, `selftest`, `synth`, `eval --delta`, `track --grid`.

use std::process::Command;

use splatting_tapir::geometry::Trajectory;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

fn stdout(c: &mut Command) -> String {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn info_and_selftest_report_the_adapter_and_every_check() {
    let info = stdout(bin().arg("info"));
    for want in [
        "adapter: ",
        "limits: max_storage_buffer_binding_size",
        "kernels chosen for",
    ] {
        assert!(info.contains(want), "{info}");
    }
    let selftest = stdout(bin().arg("selftest"));
    let checks = selftest
        .lines()
        .filter(|l| l.trim_end().ends_with(" ok"))
        .count();
    assert!(checks >= 6, "{selftest}");
    assert!(
        selftest.contains(&format!("all {checks} kernel checks passed")),
        "{selftest}"
    );
}

#[test]
fn synth_writes_a_tum_folder_and_eval_honours_delta() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("seq");
    stdout(
        bin()
            .args([
                "synth", "--scene", "orbit", "--frames", "12", "--width", "32", "--height", "24",
                "--out",
            ])
            .arg(&root),
    );
    let gt = Trajectory::read_tum(root.join("groundtruth.txt")).unwrap();
    assert_eq!(gt.len(), 12);
    let rgb = std::fs::read_dir(root.join("rgb")).unwrap().count();
    assert_eq!(rgb, 12);
    let img = image::open(
        root.join("rgb")
            .join(format!("{:.6}.png", gt.timestamps[3])),
    )
    .unwrap();
    assert_eq!((img.width(), img.height()), (32, 24));
    // The ground truth against itself: zero error; at delta 5, evo's pairs
    // (0, 5) and (5, 10), steps of delta, not all 7 overlapping pairs.
    let json = tmp.path().join("eval.json");
    stdout(
        bin()
            .args(["eval", "--delta", "5", "--gt"])
            .arg(root.join("groundtruth.txt"))
            .arg("--est")
            .arg(root.join("groundtruth.txt"))
            .arg("--json")
            .arg(&json),
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["rpe_delta_frames"], 5, "{report}");
    assert_eq!(report["rpe_pairs"], 2, "{report}");
    assert!(
        report["ate_translation"]["rmse"].as_f64().unwrap() < 1e-9,
        "{report}"
    );
}

#[test]
fn track_grid_queries_cover_every_frame_on_a_grid() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/klt/orbit");
    let out = tmp.path().join("out");
    stdout(
        bin()
            .args([
                "track",
                "--method",
                "klt",
                "--grid",
                "--num-points",
                "30",
                "--max-frames",
                "3",
                "--out",
            ])
            .arg(&out)
            .arg(&frames),
    );
    let q = splatting_tapir::track::read_queries(&out.join("queries.npy")).unwrap();
    assert_eq!(q.len(), 30);
    // A jittered grid on each frame in turn: every frame gets queries, and
    // the points spread over the image rather than bunching.
    for f in 0..3 {
        assert!(q.iter().any(|p| p.frame == f), "frame {f} has no query");
    }
    let (xs, ys): (Vec<f32>, Vec<f32>) = q.iter().map(|p| (p.x, p.y)).unzip();
    let spread = |v: &[f32]| {
        v.iter().cloned().fold(f32::MIN, f32::max) - v.iter().cloned().fold(f32::MAX, f32::min)
    };
    let img = image::open(
        std::fs::read_dir(&frames)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path(),
    )
    .unwrap();
    assert!(spread(&xs) > 0.5 * img.width() as f32 && spread(&ys) > 0.5 * img.height() as f32);
}
