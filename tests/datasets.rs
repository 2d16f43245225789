//! TUM RGB-D and KITTI readers on the committed fixtures (written by
//! tools/dataset_fixtures.py), association as `associate.py` does it, and
//! errors naming the file and line.

use std::path::{Path, PathBuf};

use splatting_tapir::datasets::tum::{read_calibration, write_calibration};
use splatting_tapir::datasets::{Freiburg, KittiCamera, KittiSequence, TumDataset};
use splatting_tapir::geometry::camera::Camera;
use splatting_tapir::geometry::{associate, DepthMap, DepthUnit};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

#[test]
fn association_is_greedy_by_difference() {
    // Nearest-neighbour would give rgb 2 the depth at .262886; associate.py
    // gives that depth to rgb 3 (closer) and leaves rgb 2 without one.
    let rgb = [0.175304, 0.211214, 0.243211, 0.275326];
    let depth = [0.160407, 0.226738, 0.262886];
    assert_eq!(associate(&rgb, &depth, 0.02), [(0, 0), (1, 1), (3, 2)]);
    // Unsorted input, strict bound, each timestamp used once.
    assert_eq!(associate(&[2.0, 1.0], &[1.005, 2.02, 1.01], 0.02), [(1, 0)]);
    assert_eq!(
        associate(&[2.0, 1.0], &[1.005, 2.0199, 1.01], 0.02),
        [(1, 0), (0, 1)]
    );
    assert!(associate(&[1.0], &[], 0.02).is_empty());
}

#[test]
fn tum_fixture_reads_with_freiburg1_calibration() {
    let ds = TumDataset::open(fixture("tum/rgbd_dataset_freiburg1_xyz")).unwrap();
    assert_eq!(ds.camera, Freiburg::Fr1.camera());
    assert_eq!(ds.camera.fx, 517.3);
    assert_eq!(ds.camera.distortion.k3, 1.1633);
    assert_eq!(ds.frames.len(), 4);
    let with_depth: Vec<bool> = ds.frames.iter().map(|f| f.depth.is_some()).collect();
    assert_eq!(with_depth, [true, true, false, true]);
    assert!(ds.frames.iter().all(|f| f.pose.is_some()));
    // rgb 1305031102.175304 pairs with ground truth .1800 (k = 1: tx 1.31).
    let p = ds.frames[0].pose.unwrap();
    assert!((p.translation.x - 1.31).abs() < 1e-9, "{p:?}");
    assert_eq!(ds.groundtruth.as_ref().unwrap().len(), 12);
    assert_eq!(ds.trajectory().len(), 4);
    let rgb = ds.read_rgb(1).unwrap();
    assert_eq!(rgb.get_pixel(5, 5).0, [40, 100, 200]);
    let d = ds.read_depth(3).unwrap().unwrap();
    assert_eq!((d.width, d.height), (640, 480));
    assert_eq!(d.at(0, 0), 1.2, "5000 + 500*2 at scale 5000");
    assert_eq!(d.at(400, 100), 0.0);
    assert!(ds.read_depth(2).unwrap().is_none());
}

#[test]
fn freiburg_presets() {
    assert_eq!(
        Freiburg::from_name("rgbd_dataset_freiburg2_desk"),
        Some(Freiburg::Fr2)
    );
    assert_eq!(Freiburg::from_name("fr3_office"), Some(Freiburg::Fr3));
    assert_eq!(Freiburg::from_name("my_room"), None);
    let fr2 = Freiburg::Fr2.camera();
    assert_eq!(
        (fr2.fx, fr2.fy, fr2.cx, fr2.cy),
        (520.9, 521.0, 325.1, 249.7)
    );
    assert_eq!(fr2.distortion.k1, 0.2312);
    assert!(Freiburg::Fr3.camera().distortion.is_none());
    assert_eq!(Freiburg::RosDefault.camera().cx, 319.5);
}

#[test]
fn malformed_tum_files_name_file_and_line() {
    let cases = [
        (
            "malformed_rgb_list",
            "malformed_rgb_list/rgb.txt:4:",
            "1 fields",
        ),
        (
            "malformed_groundtruth",
            "malformed_groundtruth/groundtruth.txt:3:",
            "'zero'",
        ),
        (
            "malformed_calibration",
            "malformed_calibration/calibration.txt:2:",
            "5 numbers",
        ),
    ];
    for (dir, at, what) in cases {
        let e = TumDataset::open(fixture(&format!("tum/{dir}")))
            .unwrap_err()
            .to_string();
        assert!(e.contains(at) && e.contains(what), "{dir}: {e}");
    }
    let e = TumDataset::open(fixture("tum/nonexistent"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nonexistent/rgb.txt"), "{e}");
}

#[test]
fn calibration_and_depth_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let cam = Camera {
        width: 64,
        height: 48,
        ..Freiburg::Fr1.camera()
    };
    let p = dir.path().join("calibration.txt");
    write_calibration(&p, &cam).unwrap();
    assert_eq!(read_calibration(&p, 64, 48).unwrap(), cam);
    let depth = DepthMap {
        width: 3,
        height: 2,
        data: vec![0.0, 1.0, 2.5, 13.2, f32::NAN, 0.00031],
        unit: DepthUnit::Metres,
    };
    let p = dir.path().join("d.png");
    depth.write_png(&p, 5000.0).unwrap();
    let back = DepthMap::read_png(&p, 5000.0).unwrap();
    // Quantised to 1/5000 m; 13.2 m is beyond 65535 / 5000 and NaN is
    // invalid: both become holes.
    let want = [0.0, 1.0, 2.5, 0.0, 0.0, 0.0004];
    for (b, w) in back.data.iter().zip(want) {
        assert!((b - w).abs() < 1e-6, "{:?}", back.data);
    }
    let rgb = fixture("tum/rgbd_dataset_freiburg1_xyz/rgb/1305031102.175304.png");
    let e = DepthMap::read_png(&rgb, 5000.0).unwrap_err().to_string();
    assert!(
        e.contains("1305031102.175304.png") && e.contains("16-bit"),
        "{e}"
    );
}

#[test]
fn kitti_sequence_reads_calibration_poses_and_times() {
    let gray = KittiSequence::open(fixture("kitti"), "00", KittiCamera::Gray).unwrap();
    assert_eq!(gray.images.len(), 3);
    assert!(gray.images[2].ends_with("image_0/000002.png"));
    assert_eq!((gray.camera.width, gray.camera.height), (12, 4));
    assert_eq!(
        (
            gray.camera.fx,
            gray.camera.fy,
            gray.camera.cx,
            gray.camera.cy
        ),
        (718.856, 718.856, 607.1928, 185.2157)
    );
    assert!((gray.baseline - 386.1448 / 718.856).abs() < 1e-12);
    let poses = gray.poses.as_ref().unwrap();
    assert_eq!(poses.len(), 3);
    assert_eq!(poses.timestamps[1], 0.1036224);
    assert!((poses.poses[2].translation.z - 1.716275).abs() < 1e-12);
    let color = KittiSequence::open(fixture("kitti"), "00", KittiCamera::Color).unwrap();
    assert!(color.images[0].ends_with("image_2/000000.png"));
    assert!((color.baseline - (45.38225 + 337.2877) / 718.856).abs() < 1e-12);

    let e = KittiSequence::open(fixture("kitti"), "01", KittiCamera::Gray)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sequences/01/calib.txt:3:") && e.contains("11 numbers"),
        "{e}"
    );
}

#[test]
fn eval_associates_trajectories_by_timestamp() {
    use splatting_tapir::geometry::Trajectory;
    let gt = Trajectory::read_tum(fixture("eval/gt.tum")).unwrap();
    // Every other pose, timestamps shifted by 5 ms: 30 of 60 associate.
    let mut est = gt.select((0..gt.len()).step_by(2));
    for t in &mut est.timestamps {
        *t += 0.005;
    }
    let dir = tempfile::tempdir().unwrap();
    let est_path = dir.path().join("est.tum");
    est.write_tum(&est_path).unwrap();
    let run = |max_diff: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["eval", "--align", "se3", "--max-diff", max_diff, "--gt"])
            .arg(fixture("eval/gt.tum"))
            .arg("--est")
            .arg(&est_path)
            .output()
            .unwrap()
    };
    let out = run("0.02");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("est.eval.json")).unwrap())
            .unwrap();
    assert_eq!(report["poses"], 30);
    assert!(report["ate_translation"]["max"].as_f64().unwrap() < 1e-9);
    let out = run("0.001");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--max-diff"), "{err}");
}

#[test]
fn malformed_kitti_poses_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("sequences/02");
    std::fs::create_dir_all(seq.join("image_0")).unwrap();
    std::fs::create_dir_all(dir.path().join("poses")).unwrap();
    let src = fixture("kitti/sequences/00");
    std::fs::copy(src.join("calib.txt"), seq.join("calib.txt")).unwrap();
    for i in 0..2 {
        let name = format!("image_0/{i:06}.png");
        std::fs::copy(src.join(&name), seq.join(&name)).unwrap();
    }
    std::fs::write(
        dir.path().join("poses/02.txt"),
        "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n",
    )
    .unwrap();
    let e = KittiSequence::open(dir.path(), "02", KittiCamera::Gray)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("poses/02.txt:2:") && e.contains("11 fields") && !e.contains("qw"),
        "{e}"
    );
    std::fs::write(dir.path().join("poses/02.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
    let e = KittiSequence::open(dir.path(), "02", KittiCamera::Gray)
        .unwrap_err()
        .to_string();
    assert!(e.contains("1 poses for 2 images"), "{e}");
}
