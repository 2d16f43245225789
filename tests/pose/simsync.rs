//! SIM-Sync: synthetic ground truth, solver agreement, certificates, robustness, fixtures.

use glam::{DMat3, DQuat, DVec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use splatting_tapir::pose::simsync::{
    certify, synchronize, DisconnectedPolicy, FrameObservations, GncOptions, GncScope, GraphConfig,
    NewtonOptions, Sim3, SimSyncConfig, SimSyncError, Solver, StaircaseOptions, SyncProblem,
    SyncSolver, ViewGraph,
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
    // Bounds at about 3x the errors measured over seeds 2..8 at this noise
    // (rotation 0.085-0.124 deg, scale 0.0007-0.0017, translation
    // 0.0036-0.0090), checked on six scenes.
    let bounded = |rot: f64, ds: f64, dt: f64, what: &str| {
        assert!(rot < 0.3, "{what}: rotation error {rot} deg");
        assert!(ds < 0.004, "{what}: scale error {ds}");
        assert!(dt < 0.02, "{what}: translation error {dt}");
    };
    bounded(rot, ds, dt, "seed 2");
    for seed in 3..8 {
        let s = scene(12, 80, noise, seed, |_, _| true);
        let rec = &synchronize(&s.frames, &complete_config()).unwrap()[0];
        let (_, ds, dt) = pose_differences(&rec.poses, &s.poses);
        bounded(
            max_rotation_error_deg(&rec.poses, &s.poses),
            ds,
            dt,
            &format!("seed {seed}"),
        );
    }
    // The error comes from the noise, not from a bias: twice the noise on
    // the same scene, about twice the rotation error.
    let s2 = scene(12, 80, 2.0 * noise, 2, |_, _| true);
    let rec2 = &synchronize(&s2.frames, &complete_config()).unwrap()[0];
    let ratio = max_rotation_error_deg(&rec2.poses, &s2.poses) / rot;
    assert!(
        (1.4..2.8).contains(&ratio),
        "rotation error grew {ratio}x with twice the noise"
    );
    let mean_residual =
        rec.points.iter().map(|p| p.residual).sum::<f64>() / rec.points.len() as f64;
    assert!(
        mean_residual < 3.0 * noise * 1.6,
        "mean fused residual {mean_residual}"
    );
}

/// Solves the same problem with the staircase and with clarabel and compares.
fn compare_with_clarabel(s: &Scene, graph: &GraphConfig, lambda: f64) {
    let g = ViewGraph::build(&s.frames, graph).unwrap();
    assert_eq!(g.components().len(), 1);
    let problem = SyncProblem::new(&g, lambda).unwrap();
    let fast = Solver::default().solve(&problem, None, 1e-9).unwrap();
    let reference = Solver::Clarabel(Default::default())
        .solve(&problem, None, 1e-6)
        .unwrap();
    assert!(fast.certificate.certified, "{:?}", fast.certificate);
    let sdp = reference.sdp_objective.unwrap();
    let f = fast.certificate.objective;
    assert!(
        (f - sdp).abs() <= 1e-6 * sdp.abs(),
        "staircase {f} vs clarabel SDP {sdp}"
    );
    assert!(
        reference.sdp_rank_ratio.unwrap() < 1e-6,
        "relaxation not tight"
    );
    let fr = reference.certificate.objective;
    assert!(
        (f - fr).abs() <= 1e-6 * fr.abs(),
        "staircase {f} vs clarabel rounded {fr}"
    );
    let worst = fast
        .x
        .iter()
        .zip(&reference.x)
        .map(|(&a, &b)| frobenius(a - b))
        .fold(0.0, f64::max);
    let ta = problem.translations(&fast.x);
    let tb = problem.translations(&reference.x);
    let worst_t = ta
        .iter()
        .zip(&tb)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-4 && worst_t < 1e-4,
        "pose differences {worst:e} {worst_t:e}"
    );
}

#[test]
fn simsync_staircase_matches_clarabel_complete_graph() {
    let s = scene(8, 40, 0.02, 3, |_, _| true);
    compare_with_clarabel(&s, &complete_config().graph, 0.0);
}

#[test]
fn simsync_staircase_matches_clarabel_windowed_with_scale_regularisation() {
    // Point k is seen by frames within 3 of its "home" frame k % 12.
    let s = scene(12, 240, 0.03, 4, |i, k| {
        (i as i64 - (k % 12) as i64).abs() <= 3
    });
    let graph = GraphConfig {
        min_shared_tracks: 5,
        temporal_window: Some(4),
        max_neighbours: None,
        far_partners: 0,
        depth_weighted: false,
    };
    compare_with_clarabel(&s, &graph, 0.5);
}

#[test]
fn simsync_gnc_estimates_its_noise_bound() {
    // 2 mm noise, and 20 % of the second observations off by 2 to 4 cm: within a loose
    // 5 cm bound, so a fixed bound keeps them, but far outside the estimate. A residual is
    // the difference of two noisy points (sigma sqrt 2 per axis, median norm 2.2 sigma, more
    // where a frame's scale is above 1), so the estimate should land near 3 x 2.2 x 2 mm =
    // 13 mm or a little above (18 mm here).
    let (n, per_pair, sigma) = (8, 30, 0.002);
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect();
    let m = pairs.len() * per_pair;
    let mut s = scene(n, m, sigma, 11, |f, k| {
        let (i, j) = pairs[k / per_pair];
        f == i || f == j
    });
    let mut rng = StdRng::seed_from_u64(12);
    for k in (0..m).filter(|k| k % 5 == 0) {
        let (_, j) = pairs[k / per_pair];
        let idx = s.frames[j]
            .tracks
            .iter()
            .position(|&t| t == k as u32)
            .unwrap();
        let dir = gauss3(&mut rng).normalize();
        s.frames[j].points[idx] += dir * rng.random_range(0.02..0.04);
    }
    let solve = |frames: &[FrameObservations], estimate_noise: bool| {
        let config = SimSyncConfig {
            graph: GraphConfig {
                min_shared_tracks: 3,
                ..GraphConfig::default()
            },
            gnc: Some(GncOptions {
                estimate_noise,
                ..GncOptions::new(0.05)
            }),
            ..SimSyncConfig::default()
        };
        synchronize(frames, &config).unwrap().remove(0)
    };
    let fixed = solve(&s.frames, false);
    let estimated = solve(&s.frames, true);
    let (gf, ge) = (fixed.report.gnc.unwrap(), estimated.report.gnc.unwrap());
    let (ef, ee) = (
        max_rotation_error_deg(&fixed.poses, &s.poses),
        max_rotation_error_deg(&estimated.poses, &s.poses),
    );
    eprintln!(
        "fixed 5 cm: {} of {} kept, {ef:.4} deg; estimated {:.4} m: {} kept, {ee:.4} deg",
        gf.inliers, gf.correspondences, ge.noise_bound, ge.inliers
    );
    assert_eq!(gf.noise_bound, 0.05);
    assert!(
        (4.0 * sigma..12.0 * sigma).contains(&ge.noise_bound),
        "estimated bound {} for {sigma} noise",
        ge.noise_bound
    );
    assert!(
        gf.inliers > m * 95 / 100,
        "the loose bound keeps the offsets"
    );
    assert!(
        (ge.inliers as f64) < 0.85 * m as f64 && (ge.inliers as f64) > 0.7 * m as f64,
        "the estimate rejects the offsets and little else: {} of {m}",
        ge.inliers
    );
    assert!(ee < 0.7 * ef, "estimated {ee} deg vs fixed {ef} deg");
    // Noise-free data: the estimate stops at a tenth of the bound.
    let exact = scene(n, m, 0.0, 11, |f, k| {
        let (i, j) = pairs[k / per_pair];
        f == i || f == j
    });
    let bound = solve(&exact.frames, true).report.gnc.unwrap().noise_bound;
    assert!((bound - 0.005).abs() < 1e-12, "floor {bound}");
}

#[test]
fn simsync_gnc_rejects_outliers() {
    // Each track is shared by exactly one frame pair, so one track is one correspondence.
    let n = 8;
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect();
    let per_pair = 25;
    let m = pairs.len() * per_pair;
    let mut s = scene(n, m, 0.01, 5, |f, k| {
        let (i, j) = pairs[k / per_pair];
        f == i || f == j
    });
    // 30 % outliers in the second observation of a track: wrong matches (a random point) and
    // bad depth (the lifted point scaled by 1.5 to 3 along its ray), alternating.
    let mut rng = StdRng::seed_from_u64(6);
    let mut outliers = 0;
    for k in 0..m {
        if k % 10 < 3 {
            let (_, j) = pairs[k / per_pair];
            let idx = s.frames[j]
                .tracks
                .iter()
                .position(|&t| t == k as u32)
                .unwrap();
            let p = &mut s.frames[j].points[idx];
            *p = if k % 2 == 0 {
                DVec3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                )
            } else {
                *p * rng.random_range(1.5..3.0)
            };
            outliers += 1;
        }
    }
    assert_eq!(outliers * 10, m * 3);
    let graph = GraphConfig {
        min_shared_tracks: 3,
        ..GraphConfig::default()
    };
    // Scale regularisation keeps the outlier-contaminated first solve from contracting the scales.
    let plain = SimSyncConfig {
        graph: graph.clone(),
        scale_regularisation: 1.0,
        ..SimSyncConfig::default()
    };
    let ls = &synchronize(&s.frames, &plain).unwrap()[0];
    let ls_err = max_rotation_error_deg(&ls.poses, &s.poses);
    assert!(
        ls_err > 1.0,
        "least squares unexpectedly accurate: {ls_err} deg"
    );
    for scope in [GncScope::Edges, GncScope::Global, GncScope::EdgesThenGlobal] {
        let robust = SimSyncConfig {
            graph: graph.clone(),
            gnc: Some(GncOptions {
                scope,
                ..GncOptions::new(0.15)
            }),
            scale_regularisation: 1.0,
            ..SimSyncConfig::default()
        };
        let rec = &synchronize(&s.frames, &robust).unwrap()[0];
        let err = max_rotation_error_deg(&rec.poses, &s.poses);
        assert!(
            err < 1.0,
            "{scope:?}: GNC rotation error {err} deg (least squares {ls_err} deg)"
        );
        let gnc = rec.report.gnc.unwrap();
        assert_eq!(gnc.correspondences, m);
        let weights = rec.weights.as_ref().unwrap();
        let g = ViewGraph::build(&s.frames, &robust.graph).unwrap();
        let mut wrong = 0;
        for (e, we) in g.edges.iter().zip(weights) {
            for (c, &w) in e.correspondences.iter().zip(we) {
                let is_outlier = c.track % 10 < 3;
                if (w > 0.5) == is_outlier {
                    wrong += 1;
                }
            }
        }
        assert!(
            wrong <= m / 100,
            "{scope:?}: {wrong} misclassified correspondences"
        );
        // The fused cloud leaves out rejected observations; an outlier track's only
        // correspondence is rejected, so neither of its views supports it and it disappears.
        assert_eq!(rec.points.len(), gnc.inliers);
        for p in &rec.points {
            let k = p.track as usize;
            assert!(k % 10 >= 3, "{scope:?}: outlier track {k} fused");
            assert_eq!(p.observations, 2, "track {k}");
            assert!((p.position - s.points[k]).length() < 0.1, "track {k}");
        }
        assert!(
            rec.report.certificate.certified,
            "{:?}",
            rec.report.certificate
        );
    }
}

fn frames_with_tracks(tracks: &[&[u32]]) -> Vec<FrameObservations> {
    tracks
        .iter()
        .map(|t| FrameObservations {
            points: t.iter().map(|&k| DVec3::new(k as f64, 1.0, 2.0)).collect(),
            tracks: t.to_vec(),
            weights: None,
        })
        .collect()
}

fn edge_list(g: &ViewGraph) -> Vec<(usize, usize, usize)> {
    g.edges
        .iter()
        .map(|e| (e.i, e.j, e.correspondences.len()))
        .collect()
}

#[test]
fn simsync_graph_rules() {
    let frames = frames_with_tracks(&[
        &[0, 1, 2, 3, 4],
        &[0, 1, 2, 3, 5],
        &[0, 1, 2, 6],
        &[0, 1, 7],
    ]);
    let all = ViewGraph::build(
        &frames,
        &GraphConfig {
            min_shared_tracks: 2,
            temporal_window: None,
            max_neighbours: None,
            far_partners: 0,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(
        edge_list(&all),
        vec![
            (0, 1, 4),
            (0, 2, 3),
            (0, 3, 2),
            (1, 2, 3),
            (1, 3, 2),
            (2, 3, 2)
        ]
    );
    let summary = all.summary();
    assert_eq!(
        (summary.frames, summary.edges, summary.correspondences),
        (4, 6, 16)
    );
    let k3 = ViewGraph::build(
        &frames,
        &GraphConfig {
            min_shared_tracks: 3,
            temporal_window: None,
            max_neighbours: None,
            far_partners: 0,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(edge_list(&k3), vec![(0, 1, 4), (0, 2, 3), (1, 2, 3)]);
    let window = ViewGraph::build(
        &frames,
        &GraphConfig {
            min_shared_tracks: 2,
            temporal_window: Some(1),
            max_neighbours: None,
            far_partners: 0,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(edge_list(&window), vec![(0, 1, 4), (1, 2, 3), (2, 3, 2)]);
    // One neighbour each: 0 -> 1 (4 shared), 1 -> 0, 2 -> 0 (3, tie with 1 broken by distance: 1),
    // so 2 -> 1; 3 -> 2 (all 2, nearest).
    let top1 = ViewGraph::build(
        &frames,
        &GraphConfig {
            min_shared_tracks: 2,
            temporal_window: None,
            max_neighbours: Some(1),
            far_partners: 0,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(edge_list(&top1), vec![(0, 1, 4), (1, 2, 3), (2, 3, 2)]);
    // And one partner more than one frame away each: 0 -> 2 (3 shared), 1 -> 3, 2 -> 0, 3 -> 1
    // (2 shared with 0 and 1, the nearer first): a loop's edges kept beside the neighbours'.
    let far1 = ViewGraph::build(
        &frames,
        &GraphConfig {
            min_shared_tracks: 2,
            temporal_window: None,
            max_neighbours: Some(1),
            far_partners: 1,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(
        edge_list(&far1),
        vec![(0, 1, 4), (0, 2, 3), (1, 2, 3), (1, 3, 2), (2, 3, 2)]
    );
    // A jump between frames 1 and 2: each side shares five tracks within
    // itself and two across. One neighbour each would split the graph;
    // the next frame is always kept.
    let jump = frames_with_tracks(&[
        &[0, 1, 2, 3, 4, 10, 11],
        &[0, 1, 2, 3, 4, 10, 11],
        &[5, 6, 7, 8, 9, 10, 11],
        &[5, 6, 7, 8, 9],
    ]);
    let split = ViewGraph::build(
        &jump,
        &GraphConfig {
            min_shared_tracks: 2,
            temporal_window: None,
            max_neighbours: Some(1),
            far_partners: 0,
            depth_weighted: false,
        },
    )
    .unwrap();
    assert_eq!(edge_list(&split), vec![(0, 1, 7), (1, 2, 2), (2, 3, 5)]);
    let c = &all.edges[0].correspondences[0];
    assert_eq!(
        (c.track, c.p, c.q, c.weight),
        (0, DVec3::new(0.0, 1.0, 2.0), DVec3::new(0.0, 1.0, 2.0), 1.0)
    );
}

#[test]
fn simsync_invalid_input_is_rejected() {
    let mut frames = frames_with_tracks(&[&[0, 1, 2], &[0, 1, 2]]);
    frames[1].tracks[2] = 1;
    let err = ViewGraph::build(&frames, &GraphConfig::default()).unwrap_err();
    assert!(
        matches!(err, SimSyncError::DuplicateTrack { frame: 1, track: 1 }),
        "{err}"
    );
    let mut frames = frames_with_tracks(&[&[0, 1, 2], &[0, 1, 2]]);
    frames[0].weights = Some(vec![1.0]);
    let err = ViewGraph::build(&frames, &GraphConfig::default()).unwrap_err();
    assert!(
        matches!(
            err,
            SimSyncError::LengthMismatch {
                frame: 0,
                points: 3,
                values: 1
            }
        ),
        "{err}"
    );
    let mut frames = frames_with_tracks(&[&[0, 1, 2], &[0, 1, 2]]);
    frames[1].points[0].x = f64::NAN;
    let err = ViewGraph::build(&frames, &GraphConfig::default()).unwrap_err();
    assert!(
        matches!(err, SimSyncError::InvalidObservation { frame: 1, index: 0 }),
        "{err}"
    );
}

#[test]
fn simsync_disconnected_graph_rejected_or_solved_per_component() {
    // Frames 0, 2, 4 see points 0..30; frames 1, 3 see points 30..60; frame 5 shares nothing.
    let s = scene(6, 60, 0.0, 7, |i, k| i < 5 && (i % 2 == 0) == (k < 30));
    let config = complete_config();
    match synchronize(&s.frames, &config) {
        Err(SimSyncError::Disconnected { components }) => {
            assert_eq!(components, vec![vec![0, 2, 4], vec![1, 3], vec![5]]);
        }
        other => panic!("expected a disconnected-graph error, got {other:?}"),
    }
    let split = SimSyncConfig {
        disconnected: DisconnectedPolicy::PerComponent,
        ..config
    };
    let recs = synchronize(&s.frames, &split).unwrap();
    assert_eq!(recs.len(), 3);
    assert_eq!(recs[0].frames, vec![0, 2, 4]);
    assert_eq!(recs[1].frames, vec![1, 3]);
    assert_eq!(recs[2].frames, vec![5]);
    assert_eq!(recs[2].graph.edges, 0);
    for rec in &recs {
        assert!(rec.report.certificate.certified);
        // Each component's world is its first frame: compare relative poses.
        let base = s.poses[rec.frames[0]];
        for (k, &f) in rec.frames.iter().enumerate() {
            let gt = s.poses[f];
            let rel_r = base.rotation.transpose() * gt.rotation;
            let rel_s = gt.scale / base.scale;
            let rel_t =
                base.rotation.transpose() * (gt.translation - base.translation) / base.scale;
            let p = rec.poses[k];
            assert!(frobenius(p.rotation - rel_r) < 1e-6);
            assert!((p.scale - rel_s).abs() < 1e-6);
            assert!((p.translation - rel_t).length() < 1e-6);
        }
    }
}

#[test]
fn simsync_certificate_rejects_non_optimal_points() {
    let s = scene(8, 50, 0.01, 8, |_, _| true);
    let g = ViewGraph::build(&s.frames, &complete_config().graph).unwrap();
    let problem = SyncProblem::new(&g, 0.0).unwrap();
    let out = Solver::default().solve(&problem, None, 1e-9).unwrap();
    assert!(out.certificate.certified);
    let mut x = out.x.clone();
    x[3] *= DMat3::from_axis_angle(DVec3::Y, 0.2);
    let bad = certify(&problem, &x, 1e-9).unwrap();
    assert!(!bad.certified, "{bad:?}");
    assert!(bad.lambda_min < -bad.tolerance);
    assert!(bad.objective > out.certificate.objective);
    assert!(bad.lower_bound <= out.certificate.objective);
}

#[test]
fn simsync_staircase_from_random_start_reaches_certified_optimum() {
    let s = scene(10, 60, 0.02, 9, |_, _| true);
    let g = ViewGraph::build(&s.frames, &complete_config().graph).unwrap();
    let problem = SyncProblem::new(&g, 0.0).unwrap();
    let cold = Solver::default().solve(&problem, None, 1e-9).unwrap();
    let mut rng = StdRng::seed_from_u64(10);
    let start: Vec<DMat3> = (0..10).map(|_| random_rotation(&mut rng)).collect();
    let warm = Solver::default()
        .solve(&problem, Some(&start), 1e-9)
        .unwrap();
    assert!(warm.certificate.certified, "{:?}", warm.certificate);
    let (a, b) = (warm.certificate.objective, cold.certificate.objective);
    assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
}

/// A fixture written by `tools/simsync_fixtures.py`: observations, graph rule and cvxpy's solution.
struct Fixture {
    frames: Vec<FrameObservations>,
    graph: GraphConfig,
    lambda: f64,
    objective: f64,
    poses: Vec<Sim3>,
}

fn optional(v: &str) -> Option<usize> {
    (v != "none").then(|| v.parse().unwrap())
}

fn load_fixture(name: &str) -> Fixture {
    let path = format!(
        "{}/tests/fixtures/simsync/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let mut fx = Fixture {
        frames: Vec::new(),
        graph: GraphConfig::default(),
        lambda: 0.0,
        objective: f64::NAN,
        poses: Vec::new(),
    };
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |k: usize| f[k].parse::<f64>().unwrap();
        match f[0] {
            "frames" => fx.frames = vec![FrameObservations::default(); f[1].parse().unwrap()],
            "min_shared_tracks" => fx.graph.min_shared_tracks = f[1].parse().unwrap(),
            "temporal_window" => fx.graph.temporal_window = optional(f[1]),
            "max_neighbours" => fx.graph.max_neighbours = optional(f[1]),
            "scale_regularisation" => fx.lambda = num(1),
            "obs" => {
                let o = &mut fx.frames[f[1].parse::<usize>().unwrap()];
                o.tracks.push(f[2].parse().unwrap());
                o.points.push(DVec3::new(num(3), num(4), num(5)));
                o.weights.get_or_insert_with(Vec::new).push(num(6));
            }
            "objective" => fx.objective = num(1),
            "pose" => fx.poses.push(Sim3 {
                scale: num(2),
                rotation: DMat3::from_cols_array(&[
                    num(3),
                    num(6),
                    num(9),
                    num(4),
                    num(7),
                    num(10),
                    num(5),
                    num(8),
                    num(11),
                ]),
                translation: DVec3::new(num(12), num(13), num(14)),
            }),
            other => panic!("{path}: unknown record {other}"),
        }
    }
    fx
}

fn check_fixture(name: &str) {
    let fx = load_fixture(name);
    let config = SimSyncConfig {
        graph: fx.graph.clone(),
        scale_regularisation: fx.lambda,
        ..SimSyncConfig::default()
    };
    let rec = &synchronize(&fx.frames, &config).unwrap()[0];
    let c = &rec.report.certificate;
    assert!(c.certified, "{c:?}");
    let rel = (c.objective - fx.objective).abs() / fx.objective.abs();
    assert!(
        rel < 1e-5,
        "{name}: objective {} vs cvxpy {} (rel {rel:e})",
        c.objective,
        fx.objective
    );
    assert_eq!(rec.poses.len(), fx.poses.len());
    let (dr, ds, dt) = pose_differences(&rec.poses, &fx.poses);
    assert!(
        dr < 1e-4 && ds < 1e-4 && dt < 1e-4,
        "{name}: pose differences {dr:e} {ds:e} {dt:e}"
    );
}

#[test]
fn simsync_matches_cvxpy_fixture_complete_graph() {
    check_fixture("complete_n6.txt");
}

#[test]
fn simsync_matches_cvxpy_fixture_windowed_weighted_regularised() {
    check_fixture("window_weighted_n10.txt");
}

#[test]
fn simsync_staircase_escape_recovers_from_unconverged_rank3_point() {
    // Two Newton steps from a random start cannot converge, so the rank-3 certificate fails and
    // the staircase must lift to rank 4 along the eigenvector of lambda_min(S), run
    // block-coordinate descent there, round and polish.
    let s = scene(10, 60, 0.02, 11, |_, _| true);
    let g = ViewGraph::build(&s.frames, &complete_config().graph).unwrap();
    let problem = SyncProblem::new(&g, 0.0).unwrap();
    let reference = Solver::default().solve(&problem, None, 1e-9).unwrap();
    let mut rng = StdRng::seed_from_u64(12);
    let start: Vec<DMat3> = (0..10).map(|_| random_rotation(&mut rng)).collect();
    let options = StaircaseOptions {
        newton: NewtonOptions {
            max_iterations: 2,
            ..NewtonOptions::default()
        },
        ..StaircaseOptions::default()
    };
    let local = Solver::Staircase(StaircaseOptions {
        max_rank: 3,
        ..options
    })
    .solve(&problem, Some(&start), 1e-9)
    .unwrap();
    assert!(!local.certificate.certified, "{:?}", local.certificate);
    let out = Solver::Staircase(options)
        .solve(&problem, Some(&start), 1e-9)
        .unwrap();
    assert!(out.escapes >= 1);
    assert!(out.certificate.certified, "{:?}", out.certificate);
    let (a, b) = (out.certificate.objective, reference.certificate.objective);
    assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
}

#[test]
fn simsync_gnc_reports_frames_it_disconnects() {
    // Frame 3's points are all wrong matches: per-edge GNC rejects its edges, and the result
    // must name the components instead of solving a disconnected problem.
    let mut s = scene(4, 40, 0.01, 13, |_, _| true);
    let mut rng = StdRng::seed_from_u64(14);
    for p in &mut s.frames[3].points {
        *p = DVec3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
        );
    }
    let config = SimSyncConfig {
        gnc: Some(GncOptions::new(0.15)),
        ..complete_config()
    };
    match synchronize(&s.frames, &config) {
        Err(SimSyncError::Disconnected { components }) => {
            assert_eq!(components, vec![vec![0, 1, 2], vec![3]]);
        }
        other => panic!("expected a disconnected-graph error, got {other:?}"),
    }
}

#[test]
fn simsync_underdetermined_pose_is_an_error_not_a_certified_answer() {
    // A frame that sees only two points can rotate freely about the line
    // through them: the solver must say so, never return certified poses.
    let config = SimSyncConfig {
        graph: GraphConfig {
            min_shared_tracks: 2,
            ..GraphConfig::default()
        },
        ..SimSyncConfig::default()
    };
    for frame in [0, 2] {
        let s = scene(4, 30, 0.0, 9, |i, k| i != frame || k < 2);
        match synchronize(&s.frames, &config) {
            Err(e) => assert!(e.to_string().contains("singular"), "{e}"),
            Ok(recs) => {
                let c = &recs[0].report.certificate;
                assert!(!c.unique && !c.certified, "frame {frame}: {c:?}");
            }
        }
    }
    // The same scene with every frame seeing everything is determined.
    let full = scene(4, 30, 0.0, 9, |_, _| true);
    let c = &synchronize(&full.frames, &config).unwrap()[0]
        .report
        .certificate;
    assert!(c.unique && c.certified, "{c:?}");
}

/// `GraphConfig::depth_weighted`: where the noise of a lifted point grows
/// with its depth (as track noise does, z·δ/f), weighting correspondences by
/// the inverse of z_p² + z_q² lowers the pose error on every seed, and
/// leaves noise-free data exact.
#[test]
fn simsync_depth_weighting_helps_where_noise_grows_with_depth() {
    let solve = |frames: &[FrameObservations], weighted: bool| {
        let mut config = complete_config();
        config.graph.depth_weighted = weighted;
        let rec = synchronize(frames, &config).unwrap().remove(0);
        assert!(
            rec.report.certificate.certified,
            "{:?}",
            rec.report.certificate
        );
        rec.poses
    };
    let exact = scene(10, 60, 0.0, 30, |_, _| true);
    let rot = max_rotation_error_deg(&solve(&exact.frames, true), &exact.poses);
    assert!(rot < 1e-4, "noise-free, weighted: {rot} deg");
    for seed in 30..34 {
        let s = scene(12, 100, 0.0, seed, |_, _| true);
        let mut rng = StdRng::seed_from_u64(seed + 100);
        // Noise 0.4 % of |z| per axis (z spans about 0 to 5 here).
        let noisy: Vec<FrameObservations> = s
            .frames
            .iter()
            .map(|f| FrameObservations {
                points: f
                    .points
                    .iter()
                    .map(|p| *p + gauss3(&mut rng) * (0.004 * p.z.abs()))
                    .collect(),
                tracks: f.tracks.clone(),
                weights: None,
            })
            .collect();
        let plain = max_rotation_error_deg(&solve(&noisy, false), &s.poses);
        let weighted = max_rotation_error_deg(&solve(&noisy, true), &s.poses);
        eprintln!(
            "seed {seed}: rotation error {plain:.4} deg unweighted, {weighted:.4} deg weighted"
        );
        assert!(
            weighted < plain,
            "seed {seed}: {weighted} deg weighted against {plain} unweighted"
        );
    }
}
