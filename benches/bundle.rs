//! Bundle adjustment (`pose::refine::bundle_adjust`) on synthetic videos
//! of growing length: cameras along a path, each of 20 points per frame seen
//! by the next 20 frames (a video's banded structure), exact observations,
//! poses started 0.1° and 1 cm off. Prints time, iterations and the
//! reprojection error before and after. `cargo bench --bench bundle`;
//! `BUNDLE_FRAMES=120,480` picks the lengths.

use std::time::Instant;

use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use splatting_tapir::geometry::Pose;
use splatting_tapir::pose::refine::{bundle_adjust, RefineOptions};
use splatting_tapir::pose::simsync::FrameObservations;

type Problem = (Vec<FrameObservations>, Vec<Pose>, Vec<(u32, DVec3)>);

fn problem(frames: usize, seed: u64) -> Problem {
    let mut rng = StdRng::seed_from_u64(seed);
    let truth: Vec<Pose> = (0..frames)
        .map(|i| Pose {
            rotation: DMat3::from_rotation_y(0.002 * i as f64),
            translation: DVec3::new(0.05 * i as f64, 0.01 * (i as f64 * 0.1).sin(), 0.0),
        })
        .collect();
    let mut obs: Vec<FrameObservations> = vec![FrameObservations::default(); frames];
    let mut points = Vec::new();
    let jitter =
        |rng: &mut StdRng, s: f64| (DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5) * s;
    for k in 0..(20 * frames) as u32 {
        let anchor = rng.random_range(0..=frames - 20);
        let x = truth[anchor].translation
            + truth[anchor].rotation
                * DVec3::new(
                    rng.random_range(-1.0..2.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(3.0..6.0),
                );
        points.push((k, x + jitter(&mut rng, 0.02)));
        for f in anchor..anchor + 20 {
            obs[f]
                .points
                .push(truth[f].rotation.transpose() * (x - truth[f].translation));
            obs[f].tracks.push(k);
        }
    }
    let start = truth
        .iter()
        .enumerate()
        .map(|(i, t)| {
            if i == 0 {
                return *t;
            }
            let axis = jitter(&mut rng, 0.004);
            Pose {
                rotation: DMat3::from_quat(DQuat::from_scaled_axis(axis)) * t.rotation,
                translation: t.translation + jitter(&mut rng, 0.02),
            }
        })
        .collect();
    (obs, start, points)
}

fn main() {
    let lengths: Vec<usize> = std::env::var("BUNDLE_FRAMES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![120, 480, 1920]);
    println!("| frames | observations | iterations | RMS before px | RMS after px | s |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for frames in lengths {
        let (obs, start, points) = problem(frames, 7);
        let all: Vec<usize> = (0..frames).collect();
        let t = Instant::now();
        let (_, _, report) = bundle_adjust(
            &obs,
            &all,
            &start,
            &points,
            &RefineOptions {
                huber_px: 100.0,
                rounds: 1,
                ..RefineOptions::default()
            },
        );
        println!(
            "| {frames} | {} | {} | {:.3} | {:.1e} | {:.2} |",
            report.observations.0,
            report.iterations,
            report.rms_px.0,
            report.rms_px.1,
            t.elapsed().as_secs_f64()
        );
    }
}
