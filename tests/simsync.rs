//! SIM-Sync: synthetic ground truth, solver agreement, certificates, robustness, fixtures.

use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use splatting_tapir::pose::simsync::{
    certify, synchronize, DisconnectedPolicy, FrameObservations, GncOptions, GraphConfig, Sim3,
    SimSyncConfig, SimSyncError, Solver, SyncProblem, SyncSolver, ViewGraph,
};

/// Synthetic scene: ground-truth frame-to-world poses (frame 0 is the world) and lifted points.
struct Scene {
    frames: Vec<FrameObservations>,
    poses: Vec<Sim3>,
    points: Vec<DVec3>,
}

fn gauss(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn gauss3(rng: &mut StdRng) -> DVec3 {
    DVec3::new(gauss(rng), gauss(rng), gauss(rng))
}

fn random_rotation(rng: &mut StdRng) -> DMat3 {
    let q = DQuat::from_xyzw(gauss(rng), gauss(rng), gauss(rng), gauss(rng)).normalize();
    DMat3::from_quat(q)
}

/// `n` frames, `m` points; point `k` is seen by frame `i` when `visible(i, k)`; isotropic
/// Gaussian noise of standard deviation `noise` on every lifted point.
fn scene(
    n: usize,
    m: usize,
    noise: f64,
    seed: u64,
    visible: impl Fn(usize, usize) -> bool,
) -> Scene {
    let mut rng = StdRng::seed_from_u64(seed);
    let poses: Vec<Sim3> = (0..n)
        .map(|i| {
            if i == 0 {
                Sim3 {
                    scale: 1.0,
                    rotation: DMat3::IDENTITY,
                    translation: DVec3::ZERO,
                }
            } else {
                Sim3 {
                    scale: rng.random_range(0.6..1.6),
                    rotation: random_rotation(&mut rng),
                    translation: DVec3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                    ),
                }
            }
        })
        .collect();
    let points: Vec<DVec3> = (0..m)
        .map(|_| {
            DVec3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            )
        })
        .collect();
    let frames = poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            let mut f = FrameObservations::default();
            for (k, &p) in points.iter().enumerate() {
                if visible(i, k) {
                    let local = pose.rotation.transpose() * (p - pose.translation) / pose.scale;
                    f.points.push(local + gauss3(&mut rng) * noise);
                    f.tracks.push(k as u32);
                }
            }
            f
        })
        .collect();
    Scene {
        frames,
        poses,
        points,
    }
}

fn rotation_error_deg(a: DMat3, b: DMat3) -> f64 {
    let m = a.transpose() * b;
    let c = ((m.x_axis.x + m.y_axis.y + m.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

fn frobenius(a: DMat3) -> f64 {
    (a.x_axis.length_squared() + a.y_axis.length_squared() + a.z_axis.length_squared()).sqrt()
}

/// Largest rotation (Frobenius), scale and translation differences between two pose sets.
fn pose_differences(a: &[Sim3], b: &[Sim3]) -> (f64, f64, f64) {
    a.iter()
        .zip(b)
        .fold((0.0_f64, 0.0_f64, 0.0_f64), |(r, s, t), (p, q)| {
            (
                r.max(frobenius(p.rotation - q.rotation)),
                s.max((p.scale - q.scale).abs()),
                t.max((p.translation - q.translation).length()),
            )
        })
}

fn max_rotation_error_deg(a: &[Sim3], b: &[Sim3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| rotation_error_deg(p.rotation, q.rotation))
        .fold(0.0, f64::max)
}

fn complete_config() -> SimSyncConfig {
    SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: 3,
            ..GraphConfig::default()
        },
        ..SimSyncConfig::default()
    }
}

#[test]
fn simsync_noise_free_recovery() {
    let s = scene(10, 60, 0.0, 1, |_, _| true);
    let recs = synchronize(&s.frames, &complete_config()).unwrap();
    assert_eq!(recs.len(), 1);
    let rec = &recs[0];
    assert_eq!(rec.graph.frames, 10);
    assert_eq!(rec.graph.edges, 45);
    assert_eq!(rec.graph.correspondences, 45 * 60);
    let (dr, ds, dt) = pose_differences(&rec.poses, &s.poses);
    assert!(
        dr < 1e-6 && ds < 1e-6 && dt < 1e-6,
        "errors {dr:e} {ds:e} {dt:e}"
    );
    let c = &rec.report.certificate;
    assert!(c.certified, "{c:?}");
    assert!(c.objective < 1e-12, "objective {:e}", c.objective);
    for p in &rec.points {
        assert_eq!(p.observations, 10);
        assert!((p.position - s.points[p.track as usize]).length() < 1e-6);
        assert!(p.residual < 1e-6);
    }
}

#[test]
fn simsync_noisy_errors_bounded_and_certified() {
    let noise = 0.01;
    let s = scene(12, 80, noise, 2, |_, _| true);
    let rec = &synchronize(&s.frames, &complete_config()).unwrap()[0];
    let c = &rec.report.certificate;
    assert!(c.certified, "{c:?}");
    assert!(c.relative_gap < 1e-9, "{c:?}");
    let rot = max_rotation_error_deg(&rec.poses, &s.poses);
    let (_, ds, dt) = pose_differences(&rec.poses, &s.poses);
    assert!(rot < 0.3, "rotation error {rot} deg");
    assert!(ds < 0.01, "scale error {ds}");
    assert!(dt < 0.03, "translation error {dt}");
    let mean_residual =
        rec.points.iter().map(|p| p.residual).sum::<f64>() / rec.points.len() as f64;
    assert!(
        mean_residual < 3.0 * noise * 1.6,
        "mean fused residual {mean_residual}"
    );
}
