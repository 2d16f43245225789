//! The synthetic benchmark: a small sequence read back through the TUM
//! reader must be photometrically consistent under its ground-truth depth,
//! poses and intrinsics, and clearly inconsistent under a perturbed pose.

use glam::{DMat3, DVec2, DVec3};
use splatting_tapir::datasets::tum::TumOptions;
use splatting_tapir::datasets::TumDataset;
use splatting_tapir::geometry::camera::{sample_depth, sample_rgb, Camera};
use splatting_tapir::geometry::{DepthMap, Pose};
use splatting_tapir::synth::{lens_distortion, write_sequence, SceneKind, SynthOptions};

/// Pixels within two pixels of a depth jump (> 3%) or a hole.
fn near_edge(d: &DepthMap) -> Vec<bool> {
    let (w, h) = (d.width as i64, d.height as i64);
    let mut edge = vec![false; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let z = d.at(x as usize, y as usize);
            let jump = [(1, 0), (0, 1)].iter().any(|(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                nx < w && ny < h && {
                    let n = d.at(nx as usize, ny as usize);
                    z <= 0.0 || n <= 0.0 || (z - n).abs() > 0.03 * z.min(n)
                }
            });
            if jump {
                for ey in (y - 2).max(0)..(y + 3).min(h) {
                    for ex in (x - 2).max(0)..(x + 3).min(w) {
                        edge[(ey * w + ex) as usize] = true;
                    }
                }
            }
        }
    }
    edge
}

/// Median absolute colour difference (0..255) between frame i's pixels and
/// where GT depth and the poses put them in frame j, over pixels seen by
/// both (depth test) and away from depth edges; with the pixel count.
fn reprojection_error(
    cam: &Camera,
    (rgb_i, depth_i, pose_i): (&image::RgbImage, &DepthMap, &Pose),
    (rgb_j, depth_j, pose_j): (&image::RgbImage, &DepthMap, &Pose),
) -> (f64, usize) {
    let (edge_i, edge_j) = (near_edge(depth_i), near_edge(depth_j));
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut diffs = Vec::new();
    for v in 0..cam.height {
        for u in 0..cam.width {
            let k = (v * cam.width + u) as usize;
            if edge_i[k] {
                continue;
            }
            let Some(p) = cam.lift(DVec2::new(u as f64, v as f64), depth_i.data[k] as f64) else {
                continue;
            };
            let world = pose_i.rotation * p + pose_i.translation;
            let q = pose_j.rotation.transpose() * (world - pose_j.translation);
            let Some(px) = cam.project(q) else { continue };
            let Some(z) = sample_depth(&depth_j.data, w, h, px) else {
                continue;
            };
            let (ru, rv) = (px.x.round() as usize, px.y.round() as usize);
            if (z - q.z).abs() > 0.02 * q.z || edge_j[rv * w + ru] {
                continue;
            }
            let Some(c) = sample_rgb(rgb_j, px) else {
                continue;
            };
            let src = rgb_i.get_pixel(u, v);
            for ch in 0..3 {
                diffs.push((c[ch] - src[ch] as f64).abs());
            }
        }
    }
    diffs.sort_by(f64::total_cmp);
    (
        diffs.get(diffs.len() / 2).copied().unwrap_or(f64::INFINITY),
        diffs.len() / 3,
    )
}

fn check_sequence(options: SynthOptions) {
    let dir = tempfile::tempdir().unwrap();
    let summary = write_sequence(dir.path(), &options).unwrap();
    let ds = TumDataset::open(dir.path()).unwrap();
    assert_eq!(ds.camera, summary.camera, "calibration.txt read back");
    assert_eq!(ds.frames.len(), options.frames);
    assert!(ds
        .frames
        .iter()
        .all(|f| f.depth.is_some() && f.pose.is_some()));
    let load = |i: usize| {
        (
            ds.read_rgb(i).unwrap(),
            ds.read_depth(i).unwrap().unwrap(),
            ds.frames[i].pose.unwrap(),
        )
    };
    for (i, j) in [(0, 1), (2, 4)] {
        let (a, b) = (load(i), load(j));
        let (good, n) = reprojection_error(&ds.camera, (&a.0, &a.1, &a.2), (&b.0, &b.1, &b.2));
        assert!(
            n > 4000,
            "{options:?} frames {i}->{j}: only {n} pixels overlap"
        );
        assert!(
            good < 3.0,
            "{options:?} frames {i}->{j}: median error {good}/255"
        );
        // 1 degree of yaw and 3 cm of sideways motion on frame j.
        let perturbed = Pose {
            rotation: b.2.rotation * DMat3::from_rotation_y(1f64.to_radians()),
            translation: b.2.translation + DVec3::new(0.03, 0.0, 0.0),
        };
        let (bad, _) = reprojection_error(&ds.camera, (&a.0, &a.1, &a.2), (&b.0, &b.1, &perturbed));
        assert!(
            bad > 3.0 * good.max(1.0),
            "{options:?} frames {i}->{j}: perturbed {bad} vs {good}"
        );
    }
    if options.corrupt_depth {
        let corrupt = TumDataset::open_with(
            dir.path(),
            &TumOptions {
                depth_list: "depth_corrupted.txt".into(),
                ..TumOptions::default()
            },
        )
        .unwrap();
        let (gt, bad) = (
            ds.read_depth(0).unwrap().unwrap(),
            corrupt.read_depth(0).unwrap().unwrap(),
        );
        let mut ratio: Vec<f32> = gt
            .data
            .iter()
            .zip(&bad.data)
            .filter(|(g, _)| **g > 0.0)
            .map(|(g, b)| b / g)
            .collect();
        ratio.sort_by(f32::total_cmp);
        let (lo, mid, hi) = (
            ratio[ratio.len() / 20],
            ratio[ratio.len() / 2],
            ratio[ratio.len() * 19 / 20],
        );
        assert!(
            (mid - 1.0).abs() > 0.02 && hi - lo > 0.04,
            "corruption too weak: {lo} {mid} {hi}"
        );
        assert!(
            lo > 0.6 && hi < 1.4,
            "corruption implausible: {lo} {mid} {hi}"
        );
    }
}

#[test]
fn synthetic_sequence_is_photometrically_consistent() {
    check_sequence(SynthOptions {
        scene: SceneKind::TexturedRoom,
        frames: 10,
        width: 160,
        height: 120,
        distortion: false,
        corrupt_depth: false,
    });
}

#[test]
fn distorted_orbit_with_corrupt_depth_is_consistent() {
    let options = SynthOptions {
        scene: SceneKind::Orbit,
        frames: 12,
        width: 160,
        height: 120,
        distortion: true,
        corrupt_depth: true,
    };
    assert_eq!(
        splatting_tapir::synth::camera(&options).distortion,
        lens_distortion()
    );
    check_sequence(options);
}

#[test]
fn unknown_scene_names_the_scenes() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .args(["synth", "--scene", "kitchen", "--out", "unused"])
        .output()
        .expect("the binary runs");
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    for name in ["textured-room", "textureless-room", "forward", "orbit"] {
        assert!(e.contains(name), "{e}");
    }
}

/// Issue 17, defect 5: a re-run with fewer frames leaves no stale frames
/// behind (a frames-folder reader would take them), and files that are not
/// synth's own are left alone.
#[test]
fn a_shorter_re_run_removes_the_frames_it_no_longer_makes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("seq");
    let options = |frames, corrupt_depth| SynthOptions {
        scene: SceneKind::Orbit,
        frames,
        width: 16,
        height: 12,
        distortion: false,
        corrupt_depth,
    };
    write_sequence(&root, &options(6, true)).unwrap();
    std::fs::write(root.join("rgb/notes.png"), b"mine").unwrap();
    write_sequence(&root, &options(3, false)).unwrap();
    let count = |d: &str| {
        std::fs::read_dir(root.join(d))
            .map(|r| r.count())
            .unwrap_or(0)
    };
    assert_eq!(count("rgb"), 3 + 1, "3 frames and the user's own file");
    assert_eq!(count("depth"), 3);
    assert!(!root.join("depth_corrupted").exists() && !root.join("depth_corrupted.txt").exists());
    assert!(root.join("rgb/notes.png").exists());
}
