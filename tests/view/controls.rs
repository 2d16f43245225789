//! Fly and orbit controls: each movement checked against what it must do to
//! the camera, with the geometry worked out independently.

use glam::{DMat3, DVec3};
use splatting_tapir::geometry::Pose;
use splatting_tapir::view::{CameraController, ControlMode, Motion};

fn start() -> CameraController {
    // At (0, 0, -4) looking at the origin, image up = world -y.
    let pose = Pose::look_at(DVec3::new(0.0, 0.0, -4.0), DVec3::ZERO, DVec3::NEG_Y);
    CameraController::new(pose, DVec3::ZERO, DVec3::NEG_Y, 2.0)
}

fn assert_rotation(m: DMat3) {
    let e = (m.transpose() * m - DMat3::IDENTITY).to_cols_array();
    assert!(e.iter().all(|v| v.abs() < 1e-9), "not orthonormal: {m:?}");
    assert!((m.determinant() - 1.0).abs() < 1e-9);
}

#[test]
fn flying_moves_along_the_cameras_own_axes() {
    let mut c = start();
    c.fly(
        Motion {
            forward: 1.0,
            ..Motion::default()
        },
        0.5,
        1.0,
    );
    // speed 2 for half a second along +z (the view axis).
    assert!((c.pose.translation - DVec3::new(0.0, 0.0, -3.0)).length() < 1e-12);
    c.fly(
        Motion {
            right: 1.0,
            down: -1.0,
            ..Motion::default()
        },
        1.0,
        4.0,
    );
    // Right is +x, up (E) is -y; Shift's boost of 4.
    assert!((c.pose.translation - DVec3::new(8.0, -8.0, -3.0)).length() < 1e-12);
    // The target travels with the camera.
    assert!((c.target - DVec3::new(8.0, -8.0, 1.0)).length() < 1e-12);
}

#[test]
fn fly_look_turns_in_place_the_way_the_mouse_moves() {
    let mut c = start();
    let before = c.pose;
    c.look(100.0, 0.0);
    assert_eq!(c.pose.translation, before.translation);
    assert_rotation(c.pose.rotation);
    // Moving the mouse right turns the view right (+x) by 100 * 0.004 rad about up.
    let f = c.forward();
    assert!(
        (f.x - 0.4f64.sin()).abs() < 1e-9 && (f.z - 0.4f64.cos()).abs() < 1e-9,
        "{f}"
    );
    assert!(f.y.abs() < 1e-12);
    // Down looks down (+y in the world here).
    c.look(0.0, 50.0);
    assert!(c.forward().y > 0.19, "{}", c.forward());
    // Yaw keeps the camera level: its x axis stays perpendicular to up.
    assert!(c.pose.rotation.col(0).dot(c.up).abs() < 1e-9);
}

#[test]
fn pitch_stops_short_of_the_pole() {
    let mut c = start();
    c.look(0.0, -100_000.0);
    let polar = c.forward().dot(c.up).acos();
    assert!(polar > 0.019 && polar < 0.021, "polar {polar}");
    assert_rotation(c.pose.rotation);
    // And from there, yaw still turns about up without rolling.
    c.look(300.0, 0.0);
    assert!(c.pose.rotation.col(0).dot(c.up).abs() < 1e-9);
}

#[test]
fn orbit_turns_about_the_target_and_keeps_looking_at_it() {
    let mut c = start();
    c.mode = ControlMode::Orbit;
    for (dx, dy) in [(120.0, 0.0), (0.0, -80.0), (-300.0, 45.0)] {
        c.look(dx, dy);
        assert_rotation(c.pose.rotation);
        let to_target = c.target - c.pose.translation;
        assert!(
            (to_target.length() - 4.0).abs() < 1e-9,
            "distance {}",
            to_target.length()
        );
        assert!(to_target.normalize().dot(c.forward()) > 1.0 - 1e-12);
    }
    // A drag to the right swings the camera to its left (-x) round the target,
    // so the scene turns with the drag.
    let mut d = start();
    d.mode = ControlMode::Orbit;
    d.look(100.0, 0.0);
    assert!(d.pose.translation.x < -1.0, "{}", d.pose.translation);
}

#[test]
fn zoom_and_focus() {
    let mut c = start();
    c.zoom(1.0);
    assert!((c.pose.translation - DVec3::new(0.0, 0.0, -3.6)).length() < 1e-12);
    c.zoom(-2.0);
    assert!((c.pose.translation.z + 3.6 / 0.81).abs() < 1e-12);
    let p = DVec3::new(1.0, 0.5, 2.0);
    c.focus(p);
    assert_eq!(c.target, p);
    assert!(((p - c.pose.translation).normalize().dot(c.forward()) - 1.0).abs() < 1e-12);
    assert_rotation(c.pose.rotation);
}

#[test]
fn jumping_to_a_camera_keeps_the_target_ahead() {
    let mut c = start();
    let pose = Pose::look_at(
        DVec3::new(3.0, 0.0, 0.0),
        DVec3::new(3.0, 0.0, 5.0),
        DVec3::NEG_Y,
    );
    c.set_pose(pose);
    assert_eq!(c.pose, pose);
    assert!((c.target - DVec3::new(3.0, 0.0, 4.0)).length() < 1e-12);
}

#[test]
fn controller_for_cameras_takes_up_and_speed_from_them() {
    // Cameras on a circle of radius 2 about (0, 0, 5), each looking at its
    // centre, with image up = world -y but tilted by 10° about z.
    let tilt = DMat3::from_rotation_z(10f64.to_radians());
    let up = tilt * DVec3::NEG_Y;
    let poses: Vec<Pose> = (0..8)
        .map(|i| {
            let a = i as f64 * 0.3;
            let eye = DVec3::new(2.0 * a.sin(), 0.0, 5.0 - 2.0 * a.cos());
            let eye = tilt * eye;
            Pose::look_at(eye, tilt * DVec3::new(0.0, 0.0, 5.0), up)
        })
        .collect();
    let c = CameraController::for_cameras(&poses);
    assert!(c.up.dot(up) > 1.0 - 1e-9, "up {}", c.up);
    assert_eq!(c.pose, poses[0]);
    assert!(c.speed > 0.0 && c.speed < 2.0, "speed {}", c.speed);
}
