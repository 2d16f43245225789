//! Query points, query files, cleaning and default resolutions.

use super::*;

#[test]
fn queries_are_seeded_in_range_and_spread() {
    let size = ImageSize::new(200, 120);
    for spec in [
        QuerySpec::Uniform {
            count: 500,
            seed: 3,
        },
        QuerySpec::JitteredGrid {
            count: 500,
            seed: 3,
        },
    ] {
        let q = spec.generate(7, size);
        assert_eq!(q.len(), 500);
        assert_eq!(q, spec.generate(7, size), "same seed, same points");
        assert!(q
            .iter()
            .all(|p| p.frame < 7 && (0.0..120.0).contains(&p.y) && (0.0..200.0).contains(&p.x)));
        // Every frame gets queries, and the image is covered: no empty 4x4 block.
        for f in 0..7 {
            assert!(q.iter().any(|p| p.frame == f), "{spec:?} frame {f}");
        }
        let mut blocks = [0usize; 16];
        for p in &q {
            blocks[(p.y / 30.0) as usize * 4 + (p.x / 50.0) as usize] += 1;
        }
        assert!(blocks.iter().all(|&b| b > 10), "{spec:?} {blocks:?}");
    }
    let grid = QuerySpec::JitteredGrid { count: 70, seed: 1 }.generate(7, size);
    let on0: Vec<_> = grid.iter().filter(|p| p.frame == 0).collect();
    assert_eq!(on0.len(), 10, "grid queries spread evenly over frames");
    assert_ne!(
        grid,
        QuerySpec::JitteredGrid { count: 70, seed: 2 }.generate(7, size)
    );
}

#[test]
fn query_files_are_read_and_bad_ones_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("q.npy");
    splatting_tapir::npy::write_f32(&good, &[2, 3], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    assert_eq!(
        read_queries(&good).unwrap(),
        vec![
            Query {
                frame: 0,
                y: 1.0,
                x: 2.0
            },
            Query {
                frame: 3,
                y: 4.0,
                x: 5.0
            }
        ]
    );
    // Rows name what is wrong: a fractional or negative frame, a NaN pixel.
    for (row, why) in [
        ([1.5, 1.0, 2.0], "t = 1.5 is not a frame index"),
        ([-1.0, 1.0, 2.0], "t = -1 is not a frame index"),
        ([0.0, f32::NAN, 2.0], "y and x must be finite"),
    ] {
        let p = dir.path().join("row.npy");
        let mut data = vec![0.0, 1.0, 2.0];
        data.extend(row);
        splatting_tapir::npy::write_f32(&p, &[2, 3], &data).unwrap();
        let e = read_queries(&p).unwrap_err().to_string();
        assert!(e.contains("row 1") && e.contains(why), "{e}");
    }
    let bad = dir.path().join("bad.npy");
    splatting_tapir::npy::write_f32(&bad, &[3, 2], &[0.0; 6]).unwrap();
    let e = read_queries(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.npy") && e.contains("N x 3") && e.contains("[3, 2]"),
        "{e}"
    );
    let e = read_queries(&dir.path().join("missing.npy"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.npy"), "{e}");
}

#[test]
fn cleaning_keeps_visible_in_image_points_per_frame() {
    // 2 tracks x 3 frames: visible, occluded, outside the image.
    let tracks = Tracks {
        points: 2,
        frames: 3,
        tracks: vec![
            5.0, 5.0, 6.0, 6.0, 7.0, 7.0, 1.0, 1.0, 250.0, 2.0, -0.5, 3.0,
        ],
        occlusion: vec![-5.0, 5.0, -5.0, -5.0, -5.0, -5.0],
        expected_dist: vec![-5.0; 6],
    };
    assert_eq!(tracks.visible(), vec![true, false, true, true, true, true]);
    let clean = VisibleTracks::new(&tracks, ImageSize::new(200, 100));
    let ids: Vec<Vec<u32>> = clean
        .frames
        .iter()
        .map(|f| f.iter().map(|o| o.track).collect())
        .collect();
    assert_eq!(ids, vec![vec![0, 1], vec![], vec![0]]);
    assert_eq!(
        clean.frames[2][0],
        Observation {
            track: 0,
            x: 7.0,
            y: 7.0
        }
    );
    assert_eq!(clean.len(), 3);
}

#[test]
fn default_resolutions_are_tapnets() {
    // tapnet's generate_default_resolutions for these sizes.
    assert_eq!(
        default_resolutions((256, 256), (256, 256)),
        vec![(256, 256)]
    );
    assert_eq!(
        default_resolutions((192, 320), (256, 256)),
        vec![(256, 256), (192, 320)]
    );
    assert_eq!(
        default_resolutions((480, 854), (256, 256)),
        vec![(256, 256), (344, 464), (480, 848)]
    );
    assert_eq!(
        default_resolutions((1080, 1920), (256, 256)),
        vec![(256, 256), (408, 496), (664, 976), (1080, 1920)]
    );
}

/// `Tracks::visible` is tapnet's rule `(1 - σ(occ)) (1 - σ(expd)) > 0.5`,
/// checked where the simpler `occ < 0` would answer otherwise.
#[test]
fn visibility_is_tapnets_rule_not_the_occlusion_sign() {
    use splatting_tapir::track::Tracks;
    let cases = [
        // (occlusion logit, expected-distance logit, visible)
        (-0.5, 0.0, false),  // occ < 0, but 0.622 x 0.5 = 0.311
        (-3.0, -3.0, true),  // 0.953 x 0.953 = 0.908
        (-2.0, -0.2, false), // 0.881 x 0.550 = 0.484
        (0.1, -9.0, false),  // occ > 0: 0.475 x 1.0
        (-1.0, -1.0, true),  // 0.731 x 0.731 = 0.534
        (-0.9, -0.9, true),  // 0.711 x 0.711 = 0.505
    ];
    let s = |x: f64| 1.0 / (1.0 + (-x).exp());
    let tracks = Tracks {
        points: cases.len(),
        frames: 1,
        tracks: vec![0.0; 2 * cases.len()],
        occlusion: cases.iter().map(|c| c.0 as f32).collect(),
        expected_dist: cases.iter().map(|c| c.1 as f32).collect(),
    };
    for (got, (occ, expd, listed)) in tracks.visible().iter().zip(&cases) {
        // The rule computed independently in f64, and by hand above.
        let want = (1.0 - s(*occ)) * (1.0 - s(*expd)) > 0.5;
        assert_eq!(want, *listed, "the table: occ {occ}, expd {expd}");
        assert_eq!(*got, want, "occ {occ}, expd {expd}");
    }
    // At least one case where occ < 0 yet invisible: the simple rule differs.
    assert!(cases
        .iter()
        .zip(tracks.visible())
        .any(|(c, v)| c.0 < 0.0 && !v));
}
