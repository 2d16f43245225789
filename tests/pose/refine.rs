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
    let mut obs: Vec<FrameObservations> = (0..frames)
        .map(|_| FrameObservations {
            points: Vec::new(),
            tracks: Vec::new(),
            weights: None,
        })
        .collect();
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
