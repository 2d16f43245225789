//! SIM-Sync benchmark: end-to-end time (graph + cost construction + solve + certificate +
//! output) on synthetic trajectories, printed as a markdown table.
//!
//! `cargo bench --bench simsync` runs the staircase at N = 50 and 300; set
//! `SIMSYNC_BENCH_CLARABEL=20,40` to add clarabel reference rows (N = 40 takes minutes).

use std::time::Instant;

use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use splatting_tapir::pose::simsync::{
    synchronize, ClarabelOptions, FrameObservations, GncOptions, GraphConfig, Sim3, SimSyncConfig,
    Solver,
};

fn gauss(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A camera moving on a circle with slowly varying scale; each track starts at a random frame
/// and is seen by the next 6 to 16 frames, with Gaussian noise on the lifted points.
fn trajectory(
    frames: usize,
    tracks: usize,
    noise: f64,
    seed: u64,
) -> (Vec<FrameObservations>, Vec<Sim3>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let raw: Vec<Sim3> = (0..frames)
        .map(|i| {
            let a = i as f64 * 0.05;
            Sim3 {
                scale: 1.0 + 0.2 * (0.3 * a).sin(),
                rotation: DMat3::from_quat(DQuat::from_euler(
                    glam::EulerRot::YXZ,
                    a,
                    0.1 * a.sin(),
                    0.05 * a.cos(),
                )),
                translation: DVec3::new(10.0 * a.sin(), 0.5 * a.cos(), 10.0 * (1.0 - a.cos())),
            }
        })
        .collect();
    // Express the ground truth in the first frame's coordinates (the solver's gauge).
    let base = raw[0];
    let poses: Vec<Sim3> = raw
        .iter()
        .map(|p| Sim3 {
            scale: p.scale / base.scale,
            rotation: base.rotation.transpose() * p.rotation,
            translation: base.rotation.transpose() * (p.translation - base.translation)
                / base.scale,
        })
        .collect();
    let mut obs = vec![FrameObservations::default(); frames];
    for track in 0..tracks {
        let home = rng.random_range(0..frames);
        let len = rng.random_range(6..=16);
        let local = DVec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(2.0..6.0),
        );
        let world = poses[home].apply(local);
        for (f, o) in obs.iter_mut().enumerate().skip(home).take(len) {
            let p = poses[f].rotation.transpose() * (world - poses[f].translation) / poses[f].scale;
            let n = DVec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * noise;
            o.points.push(p + n);
            o.tracks.push(track as u32);
        }
    }
    (obs, poses)
}

fn rotation_error_deg(a: DMat3, b: DMat3) -> f64 {
    let m = a.transpose() * b;
    (((m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0))
        .acos()
        .to_degrees()
}

/// Prints one table row; returns the objective and the poses. With `outliers > 0`, that fraction
/// of the observations (other than a track's first) is replaced by random points and GNC-TLS runs
/// (noise bound 0.05, scale regularisation 1).
fn row(frames: usize, tracks: usize, solver: Solver, outliers: f64) -> (f64, Vec<Sim3>) {
    let (mut obs, truth) = trajectory(frames, tracks, 0.005, frames as u64);
    let mut rng = StdRng::seed_from_u64(99);
    let mut seen = std::collections::HashSet::new();
    for o in obs.iter_mut() {
        for (p, &t) in o.points.iter_mut().zip(&o.tracks) {
            if !seen.insert(t) && rng.random::<f64>() < outliers {
                *p = DVec3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(2.0..6.0),
                );
            }
        }
    }
    let observations: usize = obs.iter().map(|o| o.points.len()).sum();
    let config = SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: 10,
            ..GraphConfig::default()
        },
        solver,
        gnc: (outliers > 0.0).then(|| GncOptions::new(0.05)),
        scale_regularisation: if outliers > 0.0 { 1.0 } else { 0.0 },
        ..SimSyncConfig::default()
    };
    let start = Instant::now();
    let recs = synchronize(&obs, &config).expect("benchmark problem solves");
    let total = start.elapsed();
    let rec = &recs[0];
    let t = rec.report.timings;
    let c = &rec.report.certificate;
    let rot = rec
        .poses
        .iter()
        .zip(&truth)
        .map(|(p, q)| rotation_error_deg(p.rotation, q.rotation))
        .fold(0.0, f64::max);
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    println!(
        "| {} | {frames} | {tracks} | {observations} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | **{:.1}** | {} | {:.1e} | {:.1e} | {} | {:.3} |",
        if outliers > 0.0 {
            format!("{} + GNC ({:.0} % outliers)", rec.report.solver, outliers * 100.0)
        } else {
            rec.report.solver.to_string()
        },
        rec.graph.edges,
        rec.graph.correspondences,
        ms(t.construction),
        ms(t.solve),
        ms(t.certificate),
        ms(t.output),
        ms(total),
        rec.report.iterations,
        c.lambda_min,
        c.relative_gap,
        c.certified,
        rot,
    );
    (c.objective, rec.poses.clone())
}

fn main() {
    println!("| solver | frames | tracks | observations | edges | correspondences | construction ms | solve ms | certificate ms | output ms | total ms | iterations | lambda_min(S) | rel. gap | certified | max rot. err (deg) |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let clarabel: Vec<usize> = std::env::var("SIMSYNC_BENCH_CLARABEL")
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .unwrap_or_default();
    let mut agreement = Vec::new();
    for &n in &clarabel {
        let (fa, pa) = row(n, 100 * n, Solver::default(), 0.0);
        let (fb, pb) = row(
            n,
            100 * n,
            Solver::Clarabel(ClarabelOptions::default()),
            0.0,
        );
        let pose = pa
            .iter()
            .zip(&pb)
            .map(|(a, b)| {
                let dr = a.rotation - b.rotation;
                let fro = (dr.x_axis.length_squared()
                    + dr.y_axis.length_squared()
                    + dr.z_axis.length_squared())
                .sqrt();
                fro.max((a.scale - b.scale).abs())
                    .max((a.translation - b.translation).length())
            })
            .fold(0.0, f64::max);
        agreement.push((n, (fa - fb).abs() / fb.abs(), pose));
    }
    row(50, 5_000, Solver::default(), 0.0);
    row(300, 30_000, Solver::default(), 0.0);
    row(50, 5_000, Solver::default(), 0.1);
    row(300, 30_000, Solver::default(), 0.1);
    for (n, rel, pose) in agreement {
        println!("\nN = {n}: staircase vs clarabel objective rel. difference {rel:.1e}, max pose difference {pose:.1e}");
    }
}
