//! Camera model: distortion round trips, lifting and depth sampling.

use glam::{DVec2, DVec3};
use splatting_tapir::geometry::camera::{
    sample_depth, undistort_depth, undistort_image, Camera, Distortion,
};
use splatting_tapir::geometry::{DepthMap, DepthUnit};

/// TUM RGB-D Freiburg 1 (the benchmark's published calibration): strong
/// radial distortion, a demanding case for the inverse.
fn freiburg1() -> Camera {
    Camera {
        width: 640,
        height: 480,
        fx: 517.3,
        fy: 516.5,
        cx: 318.6,
        cy: 255.3,
        distortion: Distortion {
            k1: 0.2624,
            k2: -0.9531,
            p1: -0.0054,
            p2: 0.0026,
            k3: 1.1633,
        },
    }
}

#[test]
fn undistort_then_distort_is_identity_across_the_image() {
    let cam = freiburg1();
    let mut worst = 0f64;
    for v in (0..=480).step_by(16) {
        for u in (0..=640).step_by(16) {
            let px = DVec2::new(u as f64 - 0.5, v as f64 - 0.5);
            let ray = cam
                .lift(px, 1.0)
                .expect("pixel inside the image undistorts");
            let back = cam.project(ray).expect("in front of the camera");
            worst = worst.max((back - px).length());
        }
    }
    assert!(worst < 1e-6, "worst round trip {worst:e} px");
}

#[test]
fn distort_then_undistort_is_identity() {
    let d = freiburg1().distortion;
    for i in 0..200 {
        let t = i as f64 / 200.0;
        let p = DVec2::new(0.6 * (t * 7.1).sin(), 0.45 * (t * 3.3).cos());
        let q = d.remove(d.apply(p), 1e-12).expect("converges");
        assert!((q - p).length() < 1e-9, "{p} -> {q}");
    }
    let none = Distortion::default();
    assert_eq!(
        none.remove(DVec2::new(0.3, -0.2), 1e-12),
        Some(DVec2::new(0.3, -0.2))
    );
}

#[test]
fn lift_and_project_agree_and_reject_bad_depth() {
    let cam = freiburg1();
    let p = DVec3::new(0.3, -0.2, 2.5);
    let px = cam.project(p).unwrap();
    let back = cam.lift(px, 2.5).unwrap();
    assert!((back - p).length() < 1e-9, "{back} vs {p}");
    assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(cam.lift(px, bad).is_none(), "depth {bad}");
    }
}

#[test]
fn field_of_view_default() {
    let cam = Camera::from_fov(640, 480, 90.0);
    assert!((cam.fx - 320.0).abs() < 1e-9 && cam.fy == cam.fx);
    assert_eq!((cam.cx, cam.cy), (319.5, 239.5));
    assert!(cam.distortion.is_none());
    // The documented guess for uncalibrated video: f = 1.2 x the longer side.
    let g = Camera::guess(1920, 1080);
    assert!(
        (g.fx - 2304.0).abs() < 1e-9 && (g.fy - 2304.0).abs() < 1e-9,
        "{g:?}"
    );
    assert_eq!((g.cx, g.cy), (959.5, 539.5));
}

#[test]
fn depth_sampling_is_bilinear_and_rejects_holes() {
    let (w, h) = (3, 2);
    let depth = [1.0f32, 2.0, 0.0, 3.0, 4.0, 5.0];
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(0.0, 0.0)), Some(1.0));
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(0.5, 0.5)), Some(2.5));
    assert_eq!(
        sample_depth(&depth, w, h, DVec2::new(0.25, 0.0)),
        Some(1.25)
    );
    // A neighbour is a hole (0), NaN, or outside the map.
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(1.5, 0.5)), None);
    let mut nan = depth;
    nan[4] = f32::NAN;
    assert_eq!(sample_depth(&nan, w, h, DVec2::new(0.5, 0.5)), None);
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(2.5, 0.0)), None);
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(-0.1, 0.0)), None);
    // The last row and column are reachable exactly.
    assert_eq!(sample_depth(&depth, w, h, DVec2::new(2.0, 1.0)), Some(5.0));
}

/// A distorted image whose colour is a smooth function of the *undistorted*
/// pixel position (sinusoids steep enough that 0.1 px shows), built with
/// point undistortion; whole-image undistortion must give back that
/// function at every target pixel.
#[test]
fn whole_image_undistortion_agrees_with_point_undistortion() {
    let cam = freiburg1();
    let tau = std::f64::consts::TAU;
    let colour = |p: DVec2| {
        [
            128.0 + 100.0 * (tau * p.x / 64.0).sin(),
            128.0 + 100.0 * (tau * p.y / 48.0).sin(),
            128.0,
        ]
    };
    let mut src = image::RgbImage::new(cam.width, cam.height);
    for (u, v, px) in src.enumerate_pixels_mut() {
        let und = cam.undistort_pixel(DVec2::new(u as f64, v as f64)).unwrap();
        *px = image::Rgb(colour(und).map(|c| c.round() as u8));
    }
    // Same K, and a zoomed-out K that keeps the corners.
    let zoomed = Camera {
        fx: 0.8 * cam.fx,
        fy: 0.8 * cam.fy,
        ..cam.pinhole()
    };
    for target in [cam.pinhole(), zoomed] {
        let out = undistort_image(&src, &cam, &target);
        let (mut errors, mut black) = (Vec::new(), 0);
        for (u, v, px) in out.enumerate_pixels() {
            let n = DVec2::new(
                (u as f64 - target.cx) / target.fx,
                (v as f64 - target.cy) / target.fy,
            );
            let und = DVec2::new(cam.fx * n.x + cam.cx, cam.fy * n.y + cam.cy);
            let inside = cam
                .project(DVec3::new(n.x, n.y, 1.0))
                .is_some_and(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= 639.0 && p.y <= 479.0);
            if !inside {
                assert_eq!(px.0, [0, 0, 0]);
                black += 1;
                continue;
            }
            let want = colour(und);
            for c in 0..3 {
                errors.push((px[c] as f64 - want[c]).abs());
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        let p99 = errors[errors.len() * 99 / 100];
        assert!(median <= 0.3 && p99 <= 1.2, "median {median}, p99 {p99}");
        assert!(
            errors.len() > 3 * 150_000,
            "too few pixels compared: {}",
            errors.len() / 3
        );
        if target.fx < cam.fx {
            assert!(black > 0, "a zoomed-out view shows the source's border");
        }
    }
    // Sanity: not undistorting (identity resampling) is clearly wrong somewhere.
    let same = undistort_image(&src, &cam.pinhole(), &cam.pinhole());
    let worst = same
        .enumerate_pixels()
        .map(|(u, v, px)| (px[0] as f64 - colour(DVec2::new(u as f64, v as f64))[0]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst > 50.0,
        "distortion too weak for the test to mean anything: {worst}"
    );
}

/// Depth is resampled by the nearest source pixel (no value between two
/// surfaces is invented): a map whose value names its pixel must come back
/// naming, at every target pixel, the source pixel its ray lands nearest
/// to, via point undistortion; unmapped pixels are 0 (unknown).
#[test]
fn depth_undistortion_takes_the_nearest_source_pixel() {
    let cam = freiburg1();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let src = DepthMap {
        width: w,
        height: h,
        data: (0..w * h).map(|i| 1.0 + i as f32).collect(),
        unit: DepthUnit::Metres,
    };
    let zoomed = Camera {
        fx: 0.8 * cam.fx,
        fy: 0.8 * cam.fy,
        ..cam.pinhole()
    };
    let out = undistort_depth(&src, &cam, &zoomed);
    let (mut exact, mut near_edge, mut unknown) = (0, 0, 0);
    for v in 0..h {
        for u in 0..w {
            let got = out.at(u, v);
            let n = DVec3::new(
                (u as f64 - zoomed.cx) / zoomed.fx,
                (v as f64 - zoomed.cy) / zoomed.fy,
                1.0,
            );
            let p = cam.project(n).unwrap();
            let (x, y) = (p.x.round(), p.y.round());
            if x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
                assert_eq!(got, 0.0, "({u}, {v}) maps outside the source");
                unknown += 1;
                continue;
            }
            let want = 1.0 + (y as usize * w + x as usize) as f32;
            if got == want {
                exact += 1;
            } else {
                // Only where the projection lies on a rounding boundary.
                let frac = (p - p.round()).abs();
                assert!(
                    frac.x > 0.499 || frac.y > 0.499,
                    "({u}, {v}): {got} vs {want}"
                );
                near_edge += 1;
            }
        }
    }
    assert!(
        unknown > 0,
        "the zoomed-out view should see past the source's border"
    );
    assert!(
        exact > 150_000 && near_edge < 100,
        "{exact} exact, {near_edge} on a boundary"
    );
}
