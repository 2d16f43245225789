//! TAP-Vid metrics and ground-truth tracks on a hand-computed case: a
//! fronto-parallel plane 2 m away, the camera sliding 0.1 m right per frame.

use glam::{DMat3, DVec3};
use splatting_tapir::eval::tracks::{ground_truth, tapvid_metrics};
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
    let m = tapvid_metrics(&predicted, &[true; 20], &truth, &queries, 4);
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
    let m = tapvid_metrics(&predicted, &vis, &truth, &queries, 4);
    assert_eq!(m.occlusion_accuracy, 1.0);
    assert_eq!(m.jaccard[4], 1.0);
}
