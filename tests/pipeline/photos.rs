//! Photo sets: `run --tracker sift` poses frames a tracker cannot follow
//! from SIFT matches between pairs, and `--crop-to-common` takes a folder
//! of photos of slightly different sizes (as COLMAP's undistorter writes
//! them) where plain `run` refuses it, naming the frame and the option.

use super::run::{ate_in_frame_order, intrinsics_arg, read_report, run_bin, run_output};
use std::path::Path;

/// `run ARGS…`, which must fail: its stderr.
fn run_fails(args: &[&str]) -> String {
    let o = run_output(args);
    assert!(!o.status.success(), "run {args:?} succeeded");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `frames` of the textured room at 640x480 in `dir/room`.
fn room(dir: &Path, frames: usize) -> std::path::PathBuf {
    crate::common::textured_room(&dir.join("room"), frames, (640, 480), false).root
}

/// The room's frames (`rgb/`), in name order.
fn sorted_frames(data: &Path) -> Vec<std::path::PathBuf> {
    let mut names: Vec<_> = std::fs::read_dir(data.join("rgb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    names
}

#[test]
fn sift_matches_pose_a_set_of_photos_far_apart() {
    // 12 frames over the room's 2.4 m sweep: 20 cm and several degrees
    // between shots.
    let dir = tempfile::tempdir().unwrap();
    let data = room(dir.path(), 12);
    let out = dir.path().join("out");
    let args = [
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--tracker",
        "sift",
        "--depth",
        "triangulate",
        "--until",
        "poses",
    ];
    let (_, stderr) = run_bin(&args);
    eprintln!("{stderr}");
    assert!(stderr.contains("tracks: SIFT, "), "{stderr}");
    let r = read_report(&out);
    assert_eq!(r["posed_frames"], 12, "{r}");
    assert_eq!(r["certificate"]["certified"], true, "{r}");
    let ate = r["ate_percent_of_path"].as_f64().unwrap();
    // Measured (2026-12-24): 99 features a frame, 48 of 66 pairs verified,
    // 205 tracks; ATE 0.141 % of the path. Bound about 3x.
    assert!(ate < 0.45, "ATE {ate} % of the path");
    // A re-run reuses the matches.
    let (_, stderr) = run_bin(&args);
    assert!(stderr.contains("SIFT matches reused"), "{stderr}");
    let again = read_report(&out)["ate_percent_of_path"].as_f64().unwrap();
    assert!((again - ate).abs() < 1e-9 * ate, "{again} vs {ate}");
}

#[test]
fn photos_of_slightly_different_sizes_are_cropped_to_the_size_they_share() {
    let dir = tempfile::tempdir().unwrap();
    let data = room(dir.path(), 16);
    // The frames as a folder, every third one 1 px larger on each side
    // (a border of grey), as undistorted photos differ.
    let photos = dir.path().join("photos");
    std::fs::create_dir(&photos).unwrap();
    let names = sorted_frames(&data);
    for (i, p) in names.iter().enumerate() {
        let im = image::open(p).unwrap().to_rgb8();
        let im = if i % 3 == 1 {
            let mut big = image::RgbImage::from_pixel(642, 482, image::Rgb([128, 128, 128]));
            image::imageops::replace(&mut big, &im, 1, 1);
            big
        } else {
            im
        };
        im.save(photos.join(p.file_name().unwrap())).unwrap();
    }
    let intrinsics = intrinsics_arg(&data);
    let out = dir.path().join("out");
    let base = [
        photos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--intrinsics",
        &intrinsics,
        "--until",
        "poses",
        "--points",
        "400",
    ];
    let stderr = run_fails(&base);
    assert!(
        stderr.contains("is 642x482, frame 0 is 640x480") && stderr.contains("--crop-to-common"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing is written for a refused run");
    let mut args = base.to_vec();
    args.push("--crop-to-common");
    let (_, stderr) = run_bin(&args);
    assert!(stderr.contains("16 frames of 640x480"), "{stderr}");
    // The crops are the frames themselves: the poses are those of the
    // frames as rendered, near the truth.
    let ate = ate_in_frame_order(&data, &out, 16, 30.0);
    let plain = dir.path().join("plain");
    let rgb = data.join("rgb");
    let (_, _) = run_bin(&[
        rgb.to_str().unwrap(),
        "--out",
        plain.to_str().unwrap(),
        "--intrinsics",
        &intrinsics,
        "--until",
        "poses",
        "--points",
        "400",
    ]);
    let same = ate_in_frame_order(&data, &plain, 16, 30.0);
    assert!(
        (ate - same).abs() < 1e-9,
        "cropped {ate} %, as rendered {same} %"
    );
    // Sizes more than 10 % apart are not cropped: a portrait among
    // landscapes is refused, saying so.
    image::RgbImage::from_pixel(480, 640, image::Rgb([90, 90, 90]))
        .save(photos.join("zz_portrait.png"))
        .unwrap();
    let out2 = dir.path().join("out2");
    let stderr = run_fails(&[
        photos.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
        "--crop-to-common",
    ]);
    assert!(stderr.contains("differ by more than 10 %"), "{stderr}");
}

/// A video with a jump: 15 frames of the room's sweep cut out (0.9 m).
/// KLT's tracks do not cross it, so half the frames were left unposed;
/// SIFT matched across the gap (four frames on either side) joins them.
#[test]
fn a_jump_the_tracker_cannot_follow_is_bridged_by_sift() {
    use splatting_tapir::eval::{absolute_error, Alignment};
    use splatting_tapir::geometry::Trajectory;
    let dir = tempfile::tempdir().unwrap();
    let data = room(dir.path(), 40);
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let names = sorted_frames(&data);
    let kept: Vec<usize> = (0..10).chain(25..40).collect();
    for &i in &kept {
        std::fs::copy(&names[i], frames.join(names[i].file_name().unwrap())).unwrap();
    }
    let intrinsics = intrinsics_arg(&data);
    let pose = |bridge: &str| {
        let out = dir.path().join(format!("bridge-{bridge}"));
        let (_, stderr) = run_bin(&[
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--intrinsics",
            &intrinsics,
            "--until",
            "poses",
            "--bridge-gaps",
            bridge,
        ]);
        (read_report(&out), stderr, out)
    };
    let (plain, _, _) = pose("false");
    assert_eq!(plain["posed_frames"], 15, "{plain}");
    let (r, stderr, out) = pose("true");
    assert_eq!(r["posed_frames"], 25, "{r}\n{stderr}");
    assert_eq!(r["certificate"]["certified"], true, "{r}");
    let gaps = r["tracks"]["gaps"].as_array().unwrap();
    assert_eq!(gaps.len(), 1, "{r}");
    assert_eq!(
        gaps[0]["after"],
        names[9].file_stem().unwrap().to_str().unwrap()
    );
    // Measured (2026-12-24): 2 tracks shared across the gap, 40 SIFT
    // tracks added; ATE 0.0853 % of the path (bound about 3x below).
    assert!(gaps[0]["sift_tracks"].as_u64().unwrap() >= 15, "{r}");
    assert!(stderr.contains("bridged by"), "{stderr}");
    // Against the ground truth of the kept frames.
    let est = Trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    let all = Trajectory::read_tum(data.join("groundtruth.txt")).unwrap();
    let gt = Trajectory {
        timestamps: est.timestamps.clone(),
        poses: kept.iter().map(|&i| all.poses[i]).collect(),
    };
    let ape = absolute_error(&gt, &est, Alignment::Sim3).unwrap();
    let path: f64 = gt
        .poses
        .windows(2)
        .map(|w| (w[1].translation - w[0].translation).length())
        .sum();
    let ate = 100.0 * ape.translation_stats.rmse / path;
    eprintln!("ATE {ate:.4} % of the path across the jump");
    assert!(ate < 0.26, "ATE {ate} % of the path");
}
