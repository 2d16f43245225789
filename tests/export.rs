//! COLMAP text, nerfstudio transforms.json and binary PLY: round trips,
//! the exact text layout readers expect, and the OpenCV↔OpenGL convention.

use glam::{DMat3, DVec3, Vec3};
use splatting_tapir::export::colmap::{camera_to_world, world_to_camera};
use splatting_tapir::export::nerfstudio::{opencv_to_opengl, opengl_to_opencv};
use splatting_tapir::export::{
    ply, ColmapImage, ColmapModel, ColmapPoint, ColoredPoint, NerfstudioFrame, NerfstudioTransforms,
};
use splatting_tapir::geometry::camera::{Camera, Distortion};
use splatting_tapir::geometry::Pose;

fn camera(distortion: Distortion) -> Camera {
    Camera {
        width: 640,
        height: 480,
        fx: 517.3,
        fy: 516.5,
        cx: 318.6,
        cy: 255.3,
        distortion,
    }
}

fn poses() -> Vec<Pose> {
    (0..4)
        .map(|i| {
            let a = i as f64 * 0.7;
            Pose {
                rotation: DMat3::from_euler(glam::EulerRot::YXZ, a, 0.3 - 0.2 * a, 0.1 * a),
                translation: DVec3::new(a.sin(), 0.2 * a, -1.0 + a.cos()),
            }
        })
        .collect()
}

fn same_pose(a: &Pose, b: &Pose) -> bool {
    (a.translation - b.translation).length() < 1e-12 && a.relative_to(b).angle_deg() < 1e-9
}

#[test]
fn colmap_text_model_round_trips() {
    let d = Distortion {
        k1: 0.1,
        k2: -0.05,
        p1: 0.001,
        p2: -0.002,
        k3: 0.0,
    };
    let model = ColmapModel {
        cameras: vec![
            (1, camera(d)),
            (2, camera(Distortion::default())),
            (3, camera(Distortion { k3: 0.3, ..d })),
        ],
        images: poses()
            .into_iter()
            .enumerate()
            .map(|(i, pose)| ColmapImage {
                id: i as u32 + 1,
                camera_id: 1 + (i as u32 % 3),
                name: format!("frame_{i:04}.png"),
                pose,
                points2d: if i == 0 {
                    vec![(10.5, 20.25, 1), (30.0, 40.0, -1)]
                } else {
                    Vec::new()
                },
            })
            .collect(),
        points: vec![
            ColmapPoint {
                id: 1,
                position: DVec3::new(0.1, -0.2, 3.0),
                color: [255, 128, 0],
                error: 0.5,
                track: vec![(1, 0)],
            },
            ColmapPoint {
                id: 2,
                position: DVec3::new(1.0, 2.0, 3.0),
                color: [1, 2, 3],
                error: 0.0,
                track: Vec::new(),
            },
        ],
    };
    let dir = tempfile::tempdir().unwrap();
    model.write(dir.path()).unwrap();
    let cams = std::fs::read_to_string(dir.path().join("cameras.txt")).unwrap();
    assert!(
        // COLMAP's principal point is half a pixel from OpenCV's (pixel
        // centres at 0.5): 318.6 and 255.3 here are 319.1 and 255.8 there.
        cams.contains("\n1 OPENCV 640 480 517.3 516.5 319.1 255.8 0.1 -0.05 0.001 -0.002\n"),
        "{cams}"
    );
    assert!(
        cams.contains("\n2 PINHOLE 640 480 517.3 516.5 319.1 255.8\n"),
        "{cams}"
    );
    assert!(cams.contains("\n3 FULL_OPENCV 640 480 "), "{cams}");
    let images = std::fs::read_to_string(dir.path().join("images.txt")).unwrap();
    let lines: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(lines.len(), 8, "two lines per image:\n{images}");
    assert_eq!(lines[1], "10.5 20.25 1 30 40 -1");
    assert_eq!(lines[3], "", "empty keypoint line");
    let points = std::fs::read_to_string(dir.path().join("points3D.txt")).unwrap();
    assert!(
        points.contains("\n1 0.1 -0.2 3 255 128 0 0.5 1 0\n2 1 2 3 1 2 3 0\n"),
        "{points}"
    );

    let back = ColmapModel::read(dir.path()).unwrap();
    assert_eq!(back.cameras, model.cameras);
    assert_eq!(back.points, model.points);
    for (a, b) in back.images.iter().zip(&model.images) {
        assert_eq!(
            (a.id, a.camera_id, &a.name, &a.points2d),
            (b.id, b.camera_id, &b.name, &b.points2d)
        );
        assert!(same_pose(&a.pose, &b.pose));
    }
    let leftovers = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(leftovers, 3, "temporary files left behind");
}

#[test]
fn colmap_pose_is_world_to_camera() {
    // A camera at (1, 2, 3) looking along world +x: world x is its z axis.
    let pose = Pose::look_at(
        DVec3::new(1.0, 2.0, 3.0),
        DVec3::new(5.0, 2.0, 3.0),
        DVec3::Z,
    );
    let (q, t) = world_to_camera(&pose);
    assert!(q.w >= 0.0);
    let world_point = DVec3::new(4.0, 2.0, 3.0);
    let in_camera = q * world_point + t;
    assert!(
        (in_camera - DVec3::new(0.0, 0.0, 3.0)).length() < 1e-12,
        "{in_camera}"
    );
    assert!(same_pose(&camera_to_world(q, t), &pose));
}

#[test]
fn colmap_reader_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("cameras.txt"),
        "# c\n1 FOV 640 480 500 500 320 240 0.9\n",
    )
    .unwrap();
    let e = ColmapModel::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("cameras.txt:2") && e.contains("FOV"), "{e}");
}

#[test]
fn nerfstudio_uses_opengl_axes() {
    // Identity OpenCV pose: the OpenGL camera looks down −z with y up, so
    // the y and z columns flip sign.
    let id = Pose {
        rotation: DMat3::IDENTITY,
        translation: DVec3::new(0.5, 0.0, 0.0),
    };
    let m = opencv_to_opengl(&id);
    let expect = [
        [1.0, 0.0, 0.0, 0.5],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for (r, row) in expect.iter().enumerate() {
        assert_eq!(m.row(r).to_array(), *row);
    }
    // A camera looking at the origin from +x: in OpenGL its −z axis points
    // at the target and +y is world up.
    let pose = Pose::look_at(DVec3::new(3.0, 0.0, 0.0), DVec3::ZERO, DVec3::Z);
    let m = opencv_to_opengl(&pose);
    assert!((-m.z_axis.truncate() - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
    assert!((m.y_axis.truncate() - DVec3::Z).length() < 1e-12);
    assert!(same_pose(&opengl_to_opencv(&m), &pose));
}

#[test]
fn nerfstudio_transforms_round_trip() {
    let t = NerfstudioTransforms {
        camera: camera(Distortion {
            k1: 0.2,
            k2: -0.1,
            p1: 0.01,
            p2: 0.02,
            k3: 0.0,
        }),
        frames: poses()
            .into_iter()
            .enumerate()
            .map(|(i, pose)| NerfstudioFrame {
                file_path: format!("images/frame_{i:05}.png"),
                pose,
                camera: None,
            })
            .collect(),
        ply_file_path: Some("points.ply".into()),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("transforms.json");
    t.write(&path).unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    for key in ["fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "p1", "p2"] {
        assert!(doc[key].is_number(), "{key} missing");
    }
    assert_eq!(doc["camera_model"], "OPENCV");
    // nerfstudio's pixel centres are at 0.5, as COLMAP's.
    assert_eq!(doc["cx"].as_f64().unwrap(), t.camera.cx + 0.5);
    assert_eq!(doc["cy"].as_f64().unwrap(), t.camera.cy + 0.5);
    assert_eq!(doc["frames"][2]["file_path"], "images/frame_00002.png");
    assert_eq!(
        doc["frames"][0]["transform_matrix"][3],
        serde_json::json!([0.0, 0.0, 0.0, 1.0])
    );
    let back = NerfstudioTransforms::read(&path).unwrap();
    assert_eq!(back.camera, t.camera);
    assert_eq!(back.ply_file_path, t.ply_file_path);
    for (a, b) in back.frames.iter().zip(&t.frames) {
        assert_eq!(a.file_path, b.file_path);
        assert!(same_pose(&a.pose, &b.pose));
    }
}

#[test]
fn ply_round_trip_and_layout() {
    let points: Vec<ColoredPoint> = (0..50)
        .map(|i| ColoredPoint {
            position: Vec3::new(i as f32 * 0.1, -(i as f32), 1e-3 * i as f32),
            color: [i as u8, 255 - i as u8, 7],
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("points.ply");
    ply::write(&path, &points).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let header = "ply\nformat binary_little_endian 1.0\nelement vertex 50\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
    assert!(bytes.starts_with(header.as_bytes()));
    assert_eq!(bytes.len(), header.len() + 50 * 15);
    assert_eq!(ply::read(&path).unwrap(), points);
    std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
    let e = ply::read(&path).unwrap_err().to_string();
    assert!(
        e.contains("points.ply") && e.contains("749 bytes of data after the header, 750 expected"),
        "{e}"
    );
}

/// The images.txt pose line as text against a hand-computed world-to-camera
/// quaternion and translation (a round trip through our own reader cannot
/// catch an order or sign convention).
#[test]
fn colmap_images_line_is_hand_computed_world_to_camera() {
    // Camera-to-world: 90° about z, centre (1, 2, 3). World-to-camera is
    // then -90° about z, q = (cos -45°, 0, 0, sin -45°) in COLMAP's
    // QW QX QY QZ order, and t = -R C = -(2, -1, 3).
    let pose = Pose {
        rotation: DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2),
        translation: DVec3::new(1.0, 2.0, 3.0),
    };
    let model = ColmapModel {
        cameras: vec![(1, camera(Distortion::default()))],
        images: vec![ColmapImage {
            id: 7,
            camera_id: 1,
            name: "a.png".into(),
            pose,
            points2d: Vec::new(),
        }],
        points: Vec::new(),
    };
    let text = model.images_txt();
    let line = text
        .lines()
        .find(|l| !l.starts_with('#'))
        .expect("an image line");
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!((f[0], f[8], f[9]), ("7", "1", "a.png"), "{line}");
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let want = [h, 0.0, 0.0, -h, -2.0, 1.0, -3.0];
    for (i, w) in want.iter().enumerate() {
        let got: f64 = f[1 + i].parse().unwrap();
        assert!(
            (got - w).abs() < 1e-12,
            "field {} of '{line}': {got} vs {w}",
            i + 1
        );
    }
}

/// Issue 27: the `transforms.json` layouts users bring (instant-ngp and the
/// NeRF-synthetic Blender sets: `camera_angle_x`, no `w`/`h`, extension-less
/// `file_path`, per-frame intrinsics) are read, and cameras that cannot be
/// right (a fisheye model, a negative focal, a scaled rotation) refused by
/// name; one validation for every camera source.
#[test]
fn transforms_layouts_are_read_and_impossible_cameras_refused() {
    use splatting_tapir::export::NerfstudioTransforms;
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("train")).unwrap();
    for i in 0..2 {
        image::RgbImage::new(40, 30)
            .save(dir.path().join(format!("train/r_{i}.png")))
            .unwrap();
    }
    let identity = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";
    let write = |body: &str| {
        let p = dir.path().join("transforms.json");
        std::fs::write(&p, body).unwrap();
        NerfstudioTransforms::read(&p)
    };
    let angle = 0.6911112070083618_f64; // NeRF-synthetic's camera_angle_x
    let t = write(&format!(
        r#"{{"camera_angle_x": {angle}, "frames": [
            {{"file_path": "./train/r_0", "transform_matrix": {identity}}},
            {{"file_path": "./train/r_1", "transform_matrix": {identity}, "fl_x": 50, "fl_y": 52}}]}}"#
    ))
    .unwrap();
    let c = t.camera;
    assert_eq!(
        (c.width, c.height),
        (40, 30),
        "the size from the first image"
    );
    let fx = 0.5 * 40.0 / (0.5 * angle).tan();
    assert!(
        (c.fx - fx).abs() < 1e-9 && (c.fy - fx).abs() < 1e-9,
        "{c:?}"
    );
    assert!(
        (c.cx - 19.5).abs() < 1e-12 && (c.cy - 14.5).abs() < 1e-12,
        "{c:?}"
    );
    assert_eq!(t.frames[0].file_path, "./train/r_0.png");
    assert_eq!(t.frames[0].camera, None);
    let own = t.frames[1].camera.expect("frame 1 has its own intrinsics");
    assert_eq!((own.fx, own.fy, own.width), (50.0, 52.0, 40));
    // Written back and read again: the per-frame camera survives.
    let path = dir.path().join("again.json");
    t.write(&path).unwrap();
    assert_eq!(NerfstudioTransforms::read(&path).unwrap(), t);
    let refused = [
        (
            r#"{"camera_model": "OPENCV_FISHEYE", "fl_x": 30, "w": 40, "h": 30, "frames": []}"#
                .to_string(),
            "OPENCV_FISHEYE",
        ),
        (
            format!(
                r#"{{"fl_x": -30, "w": 40, "h": 30, "frames": [{{"file_path": "a.png", "transform_matrix": {identity}}}]}}"#
            ),
            "fx = -30",
        ),
        (
            r#"{"fl_x": 30, "w": 40, "h": 30, "frames": [{"file_path": "a.png", "transform_matrix": [[2,0,0,0],[0,2,0,0],[0,0,2,0],[0,0,0,1]]}]}"#
                .to_string(),
            "not orthonormal",
        ),
        (
            format!(
                r#"{{"frames": [{{"file_path": "missing.png", "transform_matrix": {identity}}}]}}"#
            ),
            "no intrinsics",
        ),
    ];
    for (body, says) in refused {
        let e = write(&body).unwrap_err().to_string();
        assert!(
            e.contains(says) && e.contains("transforms.json"),
            "{says}: {e}"
        );
    }
}

/// Issue 29's COLMAP camera models: SIMPLE_PINHOLE, SIMPLE_RADIAL and RADIAL
/// read with COLMAP's parameter order; others refused by name; a negative
/// focal refused naming the line.
#[test]
fn colmap_camera_models_are_read_in_colmaps_order_and_others_refused() {
    let dir = tempfile::tempdir().unwrap();
    let read = |cameras: &str| {
        std::fs::write(dir.path().join("cameras.txt"), cameras).unwrap();
        std::fs::write(dir.path().join("images.txt"), "").unwrap();
        std::fs::write(dir.path().join("points3D.txt"), "").unwrap();
        ColmapModel::read(dir.path())
    };
    let m = read(
        "1 SIMPLE_PINHOLE 640 480 500 320 240\n2 SIMPLE_RADIAL 640 480 500 320.5 240.5 -0.1\n\
         3 RADIAL 640 480 510 320 240 -0.1 0.02\n",
    )
    .unwrap();
    let c = |id: u32| m.cameras.iter().find(|(i, _)| *i == id).unwrap().1;
    assert_eq!(
        (c(1).fx, c(1).fy, c(1).cx, c(1).cy),
        (500.0, 500.0, 319.5, 239.5)
    );
    assert_eq!(
        (c(2).cx, c(2).distortion.k1, c(2).distortion.k2),
        (320.0, -0.1, 0.0)
    );
    assert_eq!(
        (c(3).fx, c(3).distortion.k1, c(3).distortion.k2),
        (510.0, -0.1, 0.02)
    );
    let e = read("1 FOV 640 480 500 500 320 240 0.9\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("FOV") && e.contains("not supported"), "{e}");
    let e = read("7 PINHOLE 640 480 -500 500 320 240\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cameras.txt:1") && e.contains("camera 7") && e.contains("fx = -500"),
        "{e}"
    );
}

/// Issue 27 item 10: intrinsics that cannot be right are said.
#[test]
fn implausible_intrinsics_are_warned_about() {
    let good = Camera {
        width: 640,
        height: 480,
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
        distortion: Distortion::from_coefficients(&[0.26, -0.95, 0.0, 0.0, 1.16]),
    };
    // Freiburg 1's calibration: plausible.
    assert!(good.warnings().is_empty(), "{:?}", good.warnings());
    let folding = Camera {
        distortion: Distortion::from_coefficients(&[-1.5]),
        ..good
    };
    let w = folding.warnings();
    assert!(w.iter().any(|m| m.contains("stops growing")), "{w:?}");
    let off = Camera { cx: 2000.0, ..good };
    assert!(off.warnings().iter().any(|m| m.contains("far outside")));
}

fn colmap_fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/colmap")
        .join(name)
}

/// Issue 29: COLMAP's binary model, as COLMAP itself writes it (pycolmap
/// 4.2.1, tools/colmap_binary_fixtures.py): read to exactly the values of the
/// text model pycolmap wrote for the same reconstruction, and to the values
/// pycolmap reads back (every supported camera model, ids that are not
/// positions, a name with a space and a folder, keypoints without a point).
#[test]
fn colmap_binary_models_read_as_colmap_wrote_them() {
    let dir = colmap_fixture("models");
    let bin = ColmapModel::read(&dir.join("bin")).unwrap();
    let txt = ColmapModel::read(&dir.join("txt")).unwrap();
    assert_eq!(bin, txt, "the binary and the text model differ");
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let cams = expected["cameras"].as_object().unwrap();
    assert_eq!(bin.cameras.len(), cams.len());
    for (id, c) in &bin.cameras {
        let e = &cams[&id.to_string()];
        let p: Vec<f64> = e["params"].as_array().unwrap().iter().map(f).collect();
        let model = e["model"].as_str().unwrap();
        assert_eq!((c.width, c.height), (64, 48), "camera {id}");
        // COLMAP's principal point is half a pixel from OpenCV's.
        let (fx, fy, cx, cy) = match model {
            "SIMPLE_PINHOLE" | "SIMPLE_RADIAL" | "RADIAL" => (p[0], p[0], p[1], p[2]),
            _ => (p[0], p[1], p[2], p[3]),
        };
        assert_eq!(
            (c.fx, c.fy, c.cx + 0.5, c.cy + 0.5),
            (fx, fy, cx, cy),
            "{model}"
        );
        let d = c.distortion;
        let k = match model {
            "SIMPLE_RADIAL" | "RADIAL" => [p[3], p.get(4).copied().unwrap_or(0.0), 0.0, 0.0, 0.0],
            "OPENCV" => [p[4], p[5], p[6], p[7], 0.0],
            "FULL_OPENCV" => [p[4], p[5], p[6], p[7], p[8]],
            _ => [0.0; 5],
        };
        assert_eq!([d.k1, d.k2, d.p1, d.p2, d.k3], k, "{model}");
    }
    let images = expected["images"].as_array().unwrap();
    assert_eq!(bin.images.len(), images.len());
    for (im, e) in bin.images.iter().zip(images) {
        assert_eq!(im.id as u64, e["id"].as_u64().unwrap());
        assert_eq!(im.camera_id as u64, e["camera_id"].as_u64().unwrap());
        assert_eq!(im.name, e["name"].as_str().unwrap());
        let (q, t) = world_to_camera(&im.pose);
        let qe: Vec<f64> = e["qvec_wxyz"].as_array().unwrap().iter().map(f).collect();
        let te: Vec<f64> = e["tvec"].as_array().unwrap().iter().map(f).collect();
        // Sign-free: q and -q are one rotation.
        let dot = q.w * qe[0] + q.x * qe[1] + q.y * qe[2] + q.z * qe[3];
        assert!((dot.abs() - 1.0).abs() < 1e-12, "{}: {q:?} {qe:?}", im.name);
        assert!(
            (t - DVec3::new(te[0], te[1], te[2])).length() < 1e-12,
            "{}",
            im.name
        );
        let kp: Vec<(f64, f64, i64)> = e["points2d"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (f(&p[0]), f(&p[1]), p[2].as_i64().unwrap()))
            .collect();
        assert_eq!(im.points2d, kp, "{}", im.name);
    }
    assert!(bin.images.iter().any(|i| i.name == "frame 3.png"));
    let unset = bin
        .images
        .iter()
        .flat_map(|i| &i.points2d)
        .filter(|p| p.2 == -1)
        .count();
    assert!(
        unset > 0,
        "no keypoint without a point: the -1 path is untested"
    );
    let points = expected["points"].as_array().unwrap();
    assert_eq!(bin.points.len(), points.len());
    for (p, e) in bin.points.iter().zip(points) {
        assert_eq!(p.id, e["id"].as_u64().unwrap());
        let xyz: Vec<f64> = e["xyz"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(p.position, DVec3::new(xyz[0], xyz[1], xyz[2]));
        let rgb: Vec<u8> = e["color"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(p.color.to_vec(), rgb);
        assert_eq!(p.error, f(&e["error"]));
        let track: Vec<(u32, u32)> = e["track"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| (t[0].as_u64().unwrap() as u32, t[1].as_u64().unwrap() as u32))
            .collect();
        assert_eq!(p.track, track);
    }
    // COLMAP's folder layout is found from the scene folder.
    let scene = tempfile::tempdir().unwrap();
    let model = scene.path().join("sparse/0");
    std::fs::create_dir_all(&model).unwrap();
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::copy(dir.join("bin").join(f), model.join(f)).unwrap();
    }
    assert_eq!(ColmapModel::find(scene.path()), Some(model.clone()));
    assert_eq!(
        ColmapModel::file(&model, "images"),
        model.join("images.bin")
    );
}

/// A binary model that is not one, cut short, or of a camera model this
/// reader cannot represent: an error naming the file and the record, never a
/// panic or a huge allocation.
#[test]
fn colmap_binary_models_that_cannot_be_read_are_named() {
    let e = ColmapModel::read(&colmap_fixture("fisheye/bin"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cameras.bin") && e.contains("OPENCV_FISHEYE") && e.contains("not supported"),
        "{e}"
    );
    let src = colmap_fixture("models/bin");
    let dir = tempfile::tempdir().unwrap();
    let copy = |cut: Option<(&str, usize)>, append: Option<&str>| {
        for f in ["cameras.bin", "images.bin", "points3D.bin"] {
            let mut bytes = std::fs::read(src.join(f)).unwrap();
            if let Some((name, at)) = cut {
                if name == f {
                    bytes.truncate(at);
                }
            }
            if append == Some(f) {
                bytes.push(0);
            }
            std::fs::write(dir.path().join(f), bytes).unwrap();
        }
        ColmapModel::read(dir.path())
    };
    copy(None, None).unwrap();
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        let len = std::fs::metadata(src.join(f)).unwrap().len() as usize;
        // Every cut: inside the count, inside a record, between records.
        for at in 0..len {
            let e = copy(Some((f, at)), None).unwrap_err().to_string();
            assert!(e.contains(f), "cut at {at}: {e}");
        }
        let e = copy(None, Some(f)).unwrap_err().to_string();
        assert!(e.contains(f) && e.contains("follow the last record"), "{e}");
    }
    // A count no file can hold is refused before anything is allocated.
    let mut bytes = std::fs::read(src.join("points3D.bin")).unwrap();
    bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(dir.path().join("points3D.bin"), bytes).unwrap();
    let e = ColmapModel::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("points3D.bin") && e.contains("records"), "{e}");
}
