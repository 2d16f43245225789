//! TAP-Vid metrics and ground-truth tracks on a hand-computed case (a
//! fronto-parallel plane 2 m away, the camera sliding 0.1 m right per
//! frame), and the metrics against tapnet's own `compute_tapvid_metrics`
//! on a random case in both query modes (fixture from
//! tools/tapvid_metric_fixtures.py).

use glam::{DMat3, DVec3};
use splatting_tapir::eval::tracks::{
    ground_truth, tapvid_metrics, to_tapvid_frame, QueryMode, TrackTruth,
};
use splatting_tapir::geometry::{Camera, DepthMap, DepthUnit, Pose};
use splatting_tapir::track::Query;

#[test]
fn ground_truth_and_metrics_of_a_sliding_camera_over_a_plane() {
    let camera = Camera {
        width: 100,
        height: 80,
        fx: 100.0,
        fy: 100.0,
        cx: 49.5,
        cy: 39.5,
        distortion: Default::default(),
    };
    let depth = DepthMap {
        width: 100,
        height: 80,
        data: vec![2.0; 8000],
        unit: DepthUnit::Metres,
    };
    let poses: Vec<Pose> = (0..4)
        .map(|f| Pose {
            rotation: DMat3::IDENTITY,
            translation: DVec3::new(0.1 * f as f64, 0.0, 0.0),
        })
        .collect();
    let depths = vec![depth; 4];
    // Moving 0.1 m at 2 m with f = 100 shifts the image 5 px left per frame.
    let queries: Vec<Query> = [10.5f32, 30.5, 50.5, 70.5, 95.5]
        .iter()
        .map(|&x| Query {
            frame: 0,
            x,
            y: 40.5,
        })
        .collect();
    let truth = ground_truth(&queries, &depths, &poses, &camera, 0.03);
    for (n, q) in queries.iter().enumerate() {
        for f in 0..4 {
            let want = q.x as f64 - 5.0 * f as f64;
            let got = truth.positions[n * 4 + f];
            assert!(
                (got[0] - want).abs() < 1e-9 && (got[1] - 40.5).abs() < 1e-9,
                "point {n} frame {f}: {got:?}"
            );
            // Visible while its pixel centre stays on the image.
            assert_eq!(
                truth.visible[n * 4 + f],
                want - 0.5 >= 0.0 && want - 0.5 <= 99.0
            );
        }
    }
    // The point at x = 10.5 leaves at frame 3 (x = -4.5): one invisible pair.
    assert!(!truth.visible[3] && truth.visible[2]);
    // Predictions: every point off by 3 px in x, all predicted visible.
    let predicted: Vec<[f64; 2]> = truth.positions.iter().map(|p| [p[0] + 3.0, p[1]]).collect();
    let m = tapvid_metrics(
        &predicted,
        &[true; 20],
        &truth,
        &queries,
        4,
        QueryMode::Strided,
    );
    // 15 scored pairs (the query frames are not), 14 visible.
    assert_eq!((m.pairs, m.visible_pairs), (15, 14));
    assert!((m.occlusion_accuracy - 14.0 / 15.0).abs() < 1e-12);
    // 3 px: wrong at 1 and 2 px, right at 4, 8, 16.
    assert_eq!(m.position_accuracy, [0.0, 0.0, 1.0, 1.0, 1.0]);
    // Jaccard at 4+: TP 14, FP 1 (predicted visible, truly gone); at 1, 2: TP 0, FP 15.
    assert!((m.jaccard[2] - 14.0 / 15.0).abs() < 1e-12);
    assert!((m.jaccard[0] - 0.0).abs() < 1e-12);
    assert!((m.average_jaccard - 3.0 * 14.0 / 15.0 / 5.0).abs() < 1e-12);
    // Predicting the lost pair invisible makes the occlusion accuracy perfect.
    let mut vis = vec![true; 20];
    vis[3] = false;
    let m = tapvid_metrics(&predicted, &vis, &truth, &queries, 4, QueryMode::Strided);
    assert_eq!(m.occlusion_accuracy, 1.0);
    assert_eq!(m.jaccard[4], 1.0);
}

#[test]
fn metrics_equal_tapnets_in_both_query_modes() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/tapvid/case.json"
    ))
    .unwrap();
    let fx: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = |key: &str| fx[key].as_array().unwrap().clone();
    let queries: Vec<Query> = rows("queries_tyx")
        .iter()
        .map(|q| Query {
            frame: q[0].as_f64().unwrap() as usize,
            x: q[2].as_f64().unwrap() as f32,
            y: q[1].as_f64().unwrap() as f32,
        })
        .collect();
    let frames = rows("gt_occluded")[0].as_array().unwrap().len();
    let flags = |key: &str| -> Vec<bool> {
        rows(key)
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|v| v.as_i64() == Some(0)))
            .collect()
    };
    let xy = |key: &str| -> Vec<[f64; 2]> {
        rows(key)
            .iter()
            .flat_map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            })
            .collect()
    };
    let truth = TrackTruth {
        positions: xy("gt_tracks_xy"),
        visible: flags("gt_occluded"),
    };
    let (predicted, predicted_visible) = (xy("pred_tracks_xy"), flags("pred_occluded"));
    for (mode, key) in [(QueryMode::Strided, "strided"), (QueryMode::First, "first")] {
        let m = tapvid_metrics(
            &predicted,
            &predicted_visible,
            &truth,
            &queries,
            frames,
            mode,
        );
        let want = &fx[key];
        let close = |got: f64, name: &str| {
            let w = want[name].as_f64().unwrap();
            assert!(
                (got - w).abs() < 1e-12,
                "{key} {name}: {got} vs tapnet's {w}"
            );
        };
        close(m.occlusion_accuracy, "occlusion_accuracy");
        for (k, thr) in [1, 2, 4, 8, 16].iter().enumerate() {
            close(m.position_accuracy[k], &format!("pts_within_{thr}"));
            close(m.jaccard[k], &format!("jaccard_{thr}"));
        }
        close(m.average_jaccard, "average_jaccard");
        close(m.average_position_accuracy, "average_pts_within_thresh");
    }
    // The fixture is not degenerate: some errors sit exactly on a threshold
    // (TAP-Vid's "within" is strict) and the modes score different pairs.
    let on_threshold = predicted
        .iter()
        .zip(&truth.positions)
        .filter(|(p, g)| {
            let d = ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)).sqrt();
            [1.0, 2.0, 4.0, 8.0, 16.0]
                .iter()
                .any(|t| (d - t).abs() < 1e-9)
        })
        .count();
    assert!(
        on_threshold > 10,
        "only {on_threshold} errors on a threshold"
    );
    assert_ne!(
        fx["strided"]["average_jaccard"],
        fx["first"]["average_jaccard"]
    );
}

#[test]
fn tapvid_frame_scales_each_axis_to_256() {
    let p = to_tapvid_frame(&[[640.0, 480.0], [32.0, 24.0]], 640, 480);
    assert_eq!(p, vec![[256.0, 256.0], [12.8, 12.8]]);
}
