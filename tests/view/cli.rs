//! `splatting-tapir view` in a real window under Xvfb on lavapipe, driven by
//! a script: screenshots at the training cameras equal the offline
//! `render`, every movement changes the view, the pose a screenshot records
//! renders offline to the same image, the window closes with exit 0; with no
//! display the command fails with the advice to use xvfb-run.

use std::path::Path;
use std::process::Command;

use glam::DVec3;
use splatting_tapir::export::{ColmapImage, ColmapModel};
use splatting_tapir::geometry::{Camera, Pose, Trajectory};
use splatting_tapir::splat::ply::write_ply;

use super::render::psnr_u8;
use crate::splat::project::random_scene;

const BIN: &str = env!("CARGO_BIN_EXE_splatting-tapir");

/// A random splat scene and four cameras looking at it, written as a PLY
/// and a COLMAP model.
fn scene(dir: &Path) -> (Vec<Pose>, Camera) {
    let (host, _) = random_scene(4000, 21);
    write_ply(&dir.join("splats.ply"), &host).unwrap();
    let camera = Camera {
        width: 96,
        height: 64,
        fx: 80.0,
        fy: 80.0,
        cx: 47.5,
        cy: 31.5,
        distortion: Default::default(),
    };
    let poses: Vec<Pose> = (0..4)
        .map(|i| {
            let eye = DVec3::new(-0.6 + 0.4 * i as f64, -0.2, -0.5);
            Pose::look_at(eye, DVec3::new(0.0, 0.0, 4.0), DVec3::NEG_Y)
        })
        .collect();
    let model = ColmapModel {
        cameras: vec![(1, camera)],
        images: poses
            .iter()
            .enumerate()
            .map(|(i, p)| ColmapImage {
                id: i as u32 + 1,
                camera_id: 1,
                name: format!("view{i}.png"),
                pose: *p,
                points2d: Vec::new(),
            })
            .collect(),
        points: Vec::new(),
    };
    model.write(&dir.join("sparse")).unwrap();
    (poses, camera)
}

fn xvfb_run() -> Command {
    let found = Command::new("sh")
        .args(["-c", "command -v xvfb-run"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        found,
        "the viewer test needs xvfb-run (Debian: apt-get install xvfb xauth); .ci/run installs it"
    );
    let mut c = Command::new("xvfb-run");
    c.args(["-a", "-s", "-screen 0 640x480x24", BIN]);
    c
}

fn load(path: &Path) -> image::RgbImage {
    image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8()
}

/// Renders the pose a screenshot recorded with `render` (its TUM line and
/// the intrinsics in its JSON).
fn render_recorded(dir: &Path, shot: &str) -> image::RgbImage {
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("shots").join(shot).with_extension("json")).unwrap(),
    )
    .unwrap();
    let f = |k: &str| json[k].as_f64().unwrap();
    let out = dir.join(format!("offline_{shot}"));
    let o = Command::new(BIN)
        .arg("render")
        .arg(dir.join("splats.ply"))
        .arg("--cameras")
        .arg(dir.join("shots").join(shot).with_extension("txt"))
        .arg("--intrinsics")
        .arg(format!("{},{},{},{}", f("fx"), f("fy"), f("cx"), f("cy")))
        .arg("--size")
        .arg(format!("{}x{}", f("width"), f("height")))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    load(&out.join("frame_000000.png"))
}

fn recorded_pose(dir: &Path, shot: &str) -> Pose {
    Trajectory::read_any(dir.join("shots").join(shot).with_extension("txt"))
        .unwrap()
        .poses[0]
}

#[test]
fn a_scripted_walk_through_matches_the_offline_render() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (poses, _) = scene(dir);
    std::fs::write(
        dir.join("script.txt"),
        "# the training cameras\n\
         camera 1\nscreenshot a.png\nkey ArrowRight\nscreenshot b.png\n\
         # fly forward half a second, then look right\n\
         key KeyW 0.5\ndrag 30 -10\nscreenshot c.png\n\
         # orbit and zoom\n\
         key Tab\ndrag 60 0\nscroll 2\nscreenshot d.png\n\
         # the quad renderer at the same camera\n\
         key KeyR\nscreenshot e.png\n\
         # double click focuses on the surface under the cursor, then orbit about it\n\
         key KeyR\ndouble-click 48 32\ndrag 40 0\nscreenshot f.png\n\
         # a larger window sees more of the scene at the same focal length\n\
         resize 128 80\nwait 3\nscreenshot g.png\n\
         wait 2\nquit\n",
    )
    .unwrap();
    let o = xvfb_run()
        .arg("view")
        .arg(dir.join("splats.ply"))
        .arg("--cameras")
        .arg(dir.join("sparse"))
        .arg("--script")
        .arg(dir.join("script.txt"))
        .arg("--screenshots")
        .arg(dir.join("shots"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&o.stderr));
    // The window closed cleanly at `quit`.
    assert!(o.status.success(), "view exited with {}", o.status);
    assert!(stdout.contains("adapter: "), "the adapter is printed");
    // At the training cameras: the offline render of those cameras.
    let o = Command::new(BIN)
        .arg("render")
        .arg(dir.join("splats.ply"))
        .arg("--cameras")
        .arg(dir.join("sparse"))
        .arg("--out")
        .arg(dir.join("offline"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let shot = |n: &str| load(&dir.join("shots").join(n));
    for (name, cam) in [("a.png", 1), ("b.png", 2)] {
        let p = psnr_u8(
            &shot(name),
            &load(&dir.join(format!("offline/view{cam}.png"))),
        );
        eprintln!("{name} against camera {cam}: {p:.1} dB");
        assert!(p >= 40.0, "{name}: {p:.1} dB against camera {cam}");
        let got = recorded_pose(dir, name);
        assert!(
            (got.translation - poses[cam].translation).length() < 1e-6
                && got.relative_to(&poses[cam]).angle_deg() < 1e-4,
            "{name}: recorded {got:?}, camera {cam} {:?}",
            poses[cam]
        );
    }
    // Each movement changed the view, and the pose the screenshot recorded
    // renders offline to what the window showed (the quad path included).
    let mut before = shot("b.png");
    for name in ["c.png", "d.png", "e.png", "f.png", "g.png"] {
        let now = shot(name);
        let offline = render_recorded(dir, name);
        let p = psnr_u8(&now, &offline);
        eprintln!("{name} against the offline render of its pose: {p:.1} dB");
        assert!(p >= 40.0, "{name}: {p:.1} dB");
        if name == "g.png" {
            assert_eq!(now.dimensions(), (128, 80), "the resized window's view");
        } else if name != "e.png" {
            let moved = psnr_u8(&now, &before);
            assert!(
                moved < 30.0,
                "{name} looks like the view before it ({moved:.1} dB)"
            );
        }
        before = now;
    }
    // W for half a second moved the camera forward along camera 2's axis.
    let c = recorded_pose(dir, "c.png");
    let step = c.translation - poses[2].translation;
    assert!(step.dot(poses[2].rotation.col(2)) > 0.9 * step.length() && step.length() > 0.0);
    // R switched the renderer, and the screenshot says which one drew it.
    let json = std::fs::read_to_string(dir.join("shots/e.json")).unwrap();
    assert!(json.contains("\"renderer\": \"quads\""), "{json}");
}

#[test]
fn without_a_display_the_viewer_says_what_to_do() {
    let tmp = tempfile::tempdir().unwrap();
    scene(tmp.path());
    let o = Command::new(BIN)
        .arg("view")
        .arg(tmp.path().join("splats.ply"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert_eq!(o.status.code(), Some(1), "an error, not a crash: {stderr}");
    assert!(
        stderr.contains("no display") && stderr.contains("xvfb-run") && stderr.contains("render"),
        "{stderr}"
    );
}

#[test]
fn a_bad_script_line_is_named_before_a_window_opens() {
    let tmp = tempfile::tempdir().unwrap();
    scene(tmp.path());
    std::fs::write(tmp.path().join("s.txt"), "camera 0\nkey KeyZ\n").unwrap();
    let o = xvfb_run()
        .arg("view")
        .arg(tmp.path().join("splats.ply"))
        .arg("--script")
        .arg(tmp.path().join("s.txt"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("s.txt:2") && stderr.contains("KeyZ"),
        "{stderr}"
    );
}

/// Issue 27 item 7: `view --script … | head -c1` died at its first
/// `screenshot:` line and took no later screenshot; a closed stdout now
/// ends only the printing.
#[test]
fn a_closed_stdout_ends_only_the_printing() {
    let tmp = tempfile::tempdir().unwrap();
    scene(tmp.path());
    std::fs::write(
        tmp.path().join("s.txt"),
        "camera 1\nscreenshot a.png\ncamera 2\nscreenshot b.png\nquit\n",
    )
    .unwrap();
    let mut child = xvfb_run()
        .arg("view")
        .arg(tmp.path().join("splats.ply"))
        .arg("--cameras")
        .arg(tmp.path().join("sparse"))
        .arg("--script")
        .arg(tmp.path().join("s.txt"))
        .arg("--screenshots")
        .arg(tmp.path().join("shots"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "{}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    for shot in ["a.png", "b.png"] {
        assert!(
            tmp.path().join("shots").join(shot).is_file(),
            "{shot} not taken"
        );
    }
}
