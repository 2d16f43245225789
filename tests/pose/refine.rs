//! Bundle adjustment on a long synthetic video: cameras along a path, each
//! point seen by a window of nearby frames (so the reduced camera system is
//! banded, as a video's is), refined from perturbed poses and points back
//! to the truth.

use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use splatting_tapir::geometry::Pose;
use splatting_tapir::pose::refine::{bundle_adjust, RefineOptions};
use splatting_tapir::pose::simsync::FrameObservations;

#[test]
fn bundle_adjustment_recovers_a_long_banded_video() {
    let mut rng = StdRng::seed_from_u64(7);
    let frames = 120;
    // Camera i at x = 0.05 i, turning slowly, looking along +z.
    let truth: Vec<Pose> = (0..frames)
        .map(|i| Pose {
            rotation: DMat3::from_rotation_y(0.002 * i as f64),
            translation: DVec3::new(0.05 * i as f64, 0.01 * (i as f64 * 0.1).sin(), 0.0),
        })
        .collect();
    // Points in front of the path; point k is seen from frames anchor..anchor+20.
    let mut points = Vec::new();
    let mut obs: Vec<FrameObservations> = vec![FrameObservations::default(); frames];
    for k in 0..2000u32 {
        let anchor = rng.random_range(0..=frames - 20);
        let x = truth[anchor].translation
            + DVec3::new(
                rng.random_range(-1.0..2.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(3.0..6.0),
            );
        points.push((k, x));
        for f in anchor..anchor + 20 {
            let p = truth[f].rotation.transpose() * (x - truth[f].translation);
            assert!(p.z > 0.5, "point {k} behind frame {f}");
            obs[f].points.push(p);
            obs[f].tracks.push(k);
        }
    }
    // Start: every pose but the first off by about 0.1° and 1 cm, every point by 1 cm.
    let start: Vec<Pose> = truth
        .iter()
        .enumerate()
        .map(|(i, t)| {
            if i == 0 {
                return *t;
            }
            let axis = DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
            Pose {
                rotation: DMat3::from_quat(DQuat::from_scaled_axis(axis * 0.004)) * t.rotation,
                translation: t.translation
                    + (DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5) * 0.02,
            }
        })
        .collect();
    let noisy: Vec<(u32, DVec3)> = points
        .iter()
        .map(|&(k, x)| {
            (
                k,
                x + (DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5) * 0.02,
            )
        })
        .collect();
    let all: Vec<usize> = (0..frames).collect();
    let (refined, _, report) = bundle_adjust(
        &obs,
        &all,
        &start,
        &noisy,
        &RefineOptions {
            huber_px: 100.0,
            iterations: 50,
            rounds: 1,
            ..RefineOptions::default()
        },
    );
    eprintln!("{report:?}");
    assert!(
        report.rms_px.0 > 1.0,
        "the start is off: {:?}",
        report.rms_px
    );
    assert!(
        report.rms_px.1 < 1e-6,
        "reprojection after: {:?}",
        report.rms_px
    );
    // Directions fix everything but the scale (frame 0 is held): compare
    // rotations exactly and translations up to one scale.
    let s = refined
        .iter()
        .zip(&truth)
        .map(|(r, t)| r.translation.dot(t.translation))
        .sum::<f64>()
        / refined
            .iter()
            .map(|r| r.translation.length_squared())
            .sum::<f64>();
    for (i, (r, t)) in refined.iter().zip(&truth).enumerate() {
        let dr = DQuat::from_mat3(&(r.rotation * t.rotation.transpose()))
            .to_axis_angle()
            .1;
        assert!(dr.abs() < 1e-7, "frame {i}: rotation off by {dr} rad");
        let dt = (r.translation * s - t.translation).length();
        assert!(dt < 1e-7, "frame {i}: position off by {dt}");
    }
}

/// An unknown camera: observations normalised with a focal length a
/// quarter too long (a guess), cameras on a 60° arc around the points (the
/// rotation makes the focal observable; parallel axes would not). With
/// `refine_focal` the shared focal comes back exactly and the points fit;
/// without it the wrong focal stays in the residual.
#[test]
fn bundle_adjustment_refines_a_guessed_focal_length() {
    let mut rng = StdRng::seed_from_u64(11);
    let frames = 30;
    let guess_over_truth = 1.25;
    let truth: Vec<Pose> = (0..frames)
        .map(|i| {
            let a = (i as f64 / (frames - 1) as f64 - 0.5) * 60f64.to_radians();
            // Looking at the origin from 4 m, turning about y.
            let rotation = DMat3::from_rotation_y(a + std::f64::consts::PI);
            Pose {
                rotation,
                translation: DVec3::new(4.0 * a.sin(), 0.1 * (i as f64).cos(), 4.0 * a.cos()),
            }
        })
        .collect();
    let mut obs: Vec<FrameObservations> = vec![FrameObservations::default(); frames];
    let mut points = Vec::new();
    for k in 0..600u32 {
        let x = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        points.push((k, x));
        for (f, pose) in truth.iter().enumerate() {
            let p = pose.rotation.transpose() * (x - pose.translation);
            assert!(p.z > 1.0, "point {k} behind frame {f}");
            // What a guessed focal makes of the pixel: n = (u - c) / f_guess.
            let n = p / p.z / guess_over_truth;
            obs[f].points.push(n.truncate().extend(1.0));
            obs[f].tracks.push(k);
        }
    }
    let all: Vec<usize> = (0..frames).collect();
    let options = RefineOptions {
        focal_px: 800.0,
        huber_px: 100.0,
        iterations: 60,
        rounds: 1,
        refine_focal: true,
        ..RefineOptions::default()
    };
    let (_, _, refined) = bundle_adjust(&obs, &all, &truth, &points, &options);
    let (_, _, fixed) = bundle_adjust(
        &obs,
        &all,
        &truth,
        &points,
        &RefineOptions {
            refine_focal: false,
            ..options
        },
    );
    eprintln!("refined {refined:?}\nfixed {fixed:?}");
    assert!(
        (refined.focal_scale * guess_over_truth - 1.0).abs() < 1e-6,
        "focal scale {} (truth {})",
        refined.focal_scale,
        1.0 / guess_over_truth
    );
    assert!(refined.rms_px.1 < 1e-4, "{:?}", refined.rms_px);
    assert_eq!(fixed.focal_scale, 1.0);
    // The poses and points absorb most of the wrong focal, not all of it
    // (measured 0.78 px left, from 33.8): what the refinement has to go on.
    assert!(fixed.rms_px.1 > 0.3, "{:?}", fixed.rms_px);
}
