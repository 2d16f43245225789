//! The GPU Lucas-Kanade tracker and Shi-Tomasi corners against OpenCV 5.0.0
//! (fixtures from tools/klt_fixtures.py on synthetic frames): grey
//! conversion, pyramid and Scharr derivatives exactly; the eigenvalue map to
//! a tolerance; corners within 1 px; tracked positions to hundredths of a
//! pixel where both keep a point (OpenCV works in fixed point, this in f32).

use splatting_tapir::geometry::ImageSize;
use splatting_tapir::track::klt::{
    self, select_corners, CornerOptions, Klt, KltKernel, KltOptions,
};
use splatting_tapir::track::PointTracker;
use splatting_tapir::track::{Clip, Query};

use crate::common::{ctx, Fixture};

const SCENES: [&str; 3] = ["textured-room", "orbit", "textureless-room"];

fn frame(scene: &str, i: usize) -> image::RgbImage {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/fixtures/klt/{scene}/frame_{i}.png"));
    image::open(&path).unwrap().to_rgb8()
}

fn plane(fx: &Fixture, name: &str, index: usize, size: usize) -> Vec<f64> {
    fx.get(name)[index * size..(index + 1) * size].to_vec()
}

#[test]
fn grey_pyramid_and_derivatives_equal_opencvs() {
    for scene in SCENES {
        let fx = Fixture::load_from("klt", scene);
        let img = frame(scene, 0);
        let size = ImageSize::of(&img);
        let klt = Klt::default();
        for f in 0..3 {
            let g = klt::grey(ctx(), &frame(scene, f))
                .unwrap()
                .to_vec(ctx())
                .unwrap();
            let want = plane(&fx, "grey", f, size.pixels());
            assert!(
                g.iter().zip(&want).all(|(a, b)| *a as f64 == *b),
                "{scene} grey of frame {f}"
            );
        }
        let pyr = klt.pyramid(ctx(), &img).unwrap();
        assert_eq!(
            pyr.levels.len(),
            fx.meta("max_level_used") as usize + 1,
            "{scene}: levels"
        );
        for (l, level) in pyr.levels.iter().enumerate() {
            let got = level.image.to_vec(ctx()).unwrap();
            let want = fx.get(&format!("pyr_level{l}"));
            assert!(
                got.iter().zip(want).all(|(a, b)| *a as f64 == *b),
                "{scene}: level {l}"
            );
        }
        let dx = pyr.levels[0].dx.to_vec(ctx()).unwrap();
        let dy = pyr.levels[0].dy.to_vec(ctx()).unwrap();
        assert!(
            dx.iter()
                .zip(fx.get("scharr_dx"))
                .all(|(a, b)| *a as f64 == *b),
            "{scene}: Scharr dx"
        );
        assert!(
            dy.iter()
                .zip(fx.get("scharr_dy"))
                .all(|(a, b)| *a as f64 == *b),
            "{scene}: Scharr dy"
        );
    }
}

#[test]
fn corners_are_opencvs() {
    for scene in SCENES {
        let fx = Fixture::load_from("klt", scene);
        let img = frame(scene, 0);
        let size = ImageSize::of(&img);
        let g = klt::grey(ctx(), &img).unwrap();
        let eig = klt::min_eigen_map(ctx(), &g, size).unwrap();
        let want = fx.get("min_eig");
        let max = want.iter().fold(0.0f64, |m, v| m.max(*v));
        let worst = eig
            .iter()
            .zip(want)
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-5 * max,
            "{scene}: eigenvalue map off by {worst} of {max}"
        );
        let options = CornerOptions {
            max_corners: 200,
            quality: 0.01,
            min_distance: 5.0,
        };
        let got = select_corners(&eig, size, &options);
        let theirs = fx.get("corners");
        let m = theirs.len() / 2;
        let near = (0..m)
            .filter(|&i| {
                got.iter().any(|c| {
                    (c[0] as f64 - theirs[2 * i]).abs() <= 1.0
                        && (c[1] as f64 - theirs[2 * i + 1]).abs() <= 1.0
                })
            })
            .count();
        assert!(
            near as f64 >= 0.95 * m as f64,
            "{scene}: {near} of OpenCV's {m} corners within 1 px"
        );
        assert!(got.len() <= 200);
    }
}

/// (median, 99th percentile) of the distances between points both keep,
/// and the share of points whose status agrees.
fn compare(got: &[[f32; 2]], ok: &[bool], want: &[f64], status: &[f64]) -> (f64, f64, f64) {
    let mut d: Vec<f64> = (0..ok.len())
        .filter(|&i| ok[i] && status[i] != 0.0)
        .map(|i| {
            ((got[i][0] as f64 - want[2 * i]).powi(2)
                + (got[i][1] as f64 - want[2 * i + 1]).powi(2))
            .sqrt()
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let agree = (0..ok.len())
        .filter(|&i| ok[i] == (status[i] != 0.0))
        .count() as f64
        / ok.len() as f64;
    if d.is_empty() {
        return (0.0, 0.0, agree);
    }
    (
        d[d.len() / 2],
        d[(d.len() * 99 / 100).min(d.len() - 1)],
        agree,
    )
}

#[test]
fn lucas_kanade_matches_opencv() {
    let klt = Klt {
        options: KltOptions {
            forward_backward: None,
            ..KltOptions::default()
        },
    };
    for scene in SCENES {
        let fx = Fixture::load_from("klt", scene);
        let pyr: Vec<_> = (0..3)
            .map(|f| klt.pyramid(ctx(), &frame(scene, f)).unwrap())
            .collect();
        for set in ["corners", "grid"] {
            let start: Vec<[f32; 2]> = fx
                .get(set)
                .chunks(2)
                .map(|c| [c[0] as f32, c[1] as f32])
                .collect();
            let all = vec![true; start.len()];
            let p01: Vec<[f32; 2]> = fx
                .get(&format!("{set}_01_pts"))
                .chunks(2)
                .map(|c| [c[0] as f32, c[1] as f32])
                .collect();
            // OpenCV's 1->2 and 1->0 passes start from all its 0->1 points.
            for (pass, from, to, pts) in
                [("01", 0, 1, &start), ("12", 1, 2, &p01), ("10", 1, 0, &p01)]
            {
                let (got, ok) = klt.flow(ctx(), &pyr[from], &pyr[to], pts, &all).unwrap();
                let (median, p99, agree) = compare(
                    &got,
                    &ok,
                    fx.get(&format!("{set}_{pass}_pts")),
                    fx.get(&format!("{set}_{pass}_status")),
                );
                eprintln!("{scene} {set} {pass}: median {median:.4} px, p99 {p99:.4} px, status agrees {:.1} %", 100.0 * agree);
                assert!(median <= 0.02, "{scene} {set} {pass}: median {median}");
                assert!(p99 <= 0.1, "{scene} {set} {pass}: 99th percentile {p99}");
                assert!(
                    agree >= 0.98,
                    "{scene} {set} {pass}: status agrees on {agree}"
                );
            }
        }
    }
}

/// The subgroup-per-point solve (`lk_lanes`: padded textures, each lane's
/// band of the window unrolled) and the workgroup-per-point one
/// (`lk_level`) at every window
/// size, on OpenCV's grid points (which reach the borders) of two frame
/// pairs. Only the 21 px window has OpenCV fixtures; the other sizes
/// exercise the unrolled window's guards (one chunk, a partial last chunk,
/// the third texel of a row at 29 and 31 px).
#[test]
fn both_solves_agree_at_every_window_size() {
    let fx = Fixture::load_from("klt", "orbit");
    let frames: Vec<_> = (0..3).map(|f| frame("orbit", f)).collect();
    let start: Vec<[f32; 2]> = fx
        .get("grid")
        .chunks(2)
        .map(|c| [c[0] as f32, c[1] as f32])
        .collect();
    let all = vec![true; start.len()];
    for window in [3, 7, 13, 21, 29, 31] {
        let run = |kernel| {
            let klt = Klt {
                options: KltOptions {
                    window,
                    forward_backward: None,
                    kernel,
                    ..KltOptions::default()
                },
            };
            let pyr: Vec<_> = frames
                .iter()
                .map(|f| klt.pyramid(ctx(), f).unwrap())
                .collect();
            [(0, 1), (2, 1)].map(|(a, b)| klt.flow(ctx(), &pyr[a], &pyr[b], &start, &all).unwrap())
        };
        let size = ImageSize::of(&frames[0]);
        for (kernel, want) in [
            (KltKernel::Lanes, KltKernel::Lanes),
            (KltKernel::Workgroups, KltKernel::Workgroups),
        ] {
            let klt = Klt {
                options: KltOptions {
                    window,
                    kernel,
                    ..KltOptions::default()
                },
            };
            assert_eq!(
                klt.kernel_for(ctx(), size),
                want,
                "window {window}: {kernel:?} runs"
            );
        }
        let lanes = run(KltKernel::Lanes);
        let groups = run(KltKernel::Workgroups);
        for (pair, ((pl, sl), (pg, sg))) in lanes.iter().zip(&groups).enumerate() {
            let kept: Vec<usize> = (0..start.len()).filter(|&i| sl[i] && sg[i]).collect();
            let agree = sl.iter().zip(sg).filter(|(a, b)| a == b).count();
            let mut d: Vec<f32> = kept
                .iter()
                .map(|&i| ((pl[i][0] - pg[i][0]).powi(2) + (pl[i][1] - pg[i][1]).powi(2)).sqrt())
                .collect();
            d.sort_by(f32::total_cmp);
            let close = d.iter().filter(|&&x| x <= 1e-3).count();
            let worst = d.last().copied().unwrap_or(0.0);
            eprintln!(
                "window {window} pair {pair}: {} kept by both, status agrees on {agree}/{}, \
                 {close} within 1e-3 px, largest difference {worst:.2e} px",
                kept.len(),
                start.len()
            );
            // The per-workgroup solve sums the mismatch in f32, whose
            // products round past 2^24; the per-point one sums it in exact
            // integers. A 3 px window is ill-conditioned enough to carry that
            // rounding to a few hundredths of a pixel on one point.
            assert!(
                kept.len() * 2 > start.len(),
                "window {window} pair {pair}: {} tracked",
                kept.len()
            );
            assert!(
                agree * 100 >= start.len() * 99,
                "window {window} pair {pair}: status agrees on {agree}"
            );
            assert!(
                close * 100 >= kept.len() * 95,
                "window {window} pair {pair}: {close} within 1e-3 px"
            );
            assert!(
                worst <= 0.05,
                "window {window} pair {pair}: positions differ by {worst} px"
            );
        }
    }
}

#[test]
fn tracks_run_forwards_and_backwards_from_each_query_and_lost_stays_lost() {
    let frames: Vec<_> = (0..3).map(|f| frame("textured-room", f)).collect();
    let clip = Clip::new(frames).unwrap();
    let klt = Klt::default();
    let corners = klt::corner_queries(ctx(), &clip, &[1], 40, &CornerOptions::default()).unwrap();
    assert_eq!(corners.len(), 40);
    let tracks = klt.track(ctx(), &clip, &corners).unwrap();
    let vis = tracks.visible();
    for (n, q) in corners.iter().enumerate() {
        // The query frame holds the query itself.
        let i = n * 3 + 1;
        assert_eq!([tracks.tracks[2 * i], tracks.tracks[2 * i + 1]], [q.x, q.y]);
        assert!(vis[i]);
    }
    // Most corners survive both directions with the forward-backward check on.
    let kept = (0..40).filter(|n| vis[n * 3] && vis[n * 3 + 2]).count();
    assert!(kept >= 30, "only {kept} of 40 corners kept");
    // Lost stays lost. With a zero forward-backward limit every point is
    // lost between two different frames (its round trip is never exactly
    // 0); the next pair is one frame twice, where the round trip is exactly
    // 0, so a lost point tracked on would be visible again there.
    let strict = Klt {
        options: KltOptions {
            forward_backward: Some(0.0),
            ..KltOptions::default()
        },
    };
    let f1 = frame("textured-room", 1);
    let repeat = Clip::new(vec![frame("textured-room", 0), f1.clone(), f1]).unwrap();
    let starts: Vec<Query> = corners[..10]
        .iter()
        .map(|q| Query { frame: 0, ..*q })
        .collect();
    let v = strict.track(ctx(), &repeat, &starts).unwrap().visible();
    for n in 0..10 {
        assert!(
            v[n * 3] && !v[n * 3 + 1],
            "point {n} should be lost between frames 0 and 1"
        );
        assert!(!v[n * 3 + 2], "lost point {n} came back");
    }
    // The identical pair alone keeps every point (so the check above bites).
    let same = Clip::new(vec![frame("textured-room", 1), frame("textured-room", 1)]).unwrap();
    let v = strict.track(ctx(), &same, &starts).unwrap().visible();
    assert!(
        (0..10).all(|n| v[n * 2 + 1]),
        "a repeated frame loses points: {v:?}"
    );
    // Queries off the image are refused with the query named.
    let e = klt
        .track(
            ctx(),
            &clip,
            &[Query {
                frame: 0,
                x: -1.0,
                y: 3.0,
            }],
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("query 0"), "{e}");
}

#[test]
fn redetection_adds_corners_away_from_the_live_tracks() {
    let frames: Vec<_> = (0..3).map(|f| frame("textured-room", f)).collect();
    let clip = Clip::new(frames).unwrap();
    let klt = Klt::default();
    let options = CornerOptions::default();
    let queries = klt::corner_queries(ctx(), &clip, &[0], 30, &options).unwrap();
    let tracks = klt.track(ctx(), &clip, &queries).unwrap();
    let fresh = klt::redetect(ctx(), &clip, &tracks, 2, 25, &options).unwrap();
    assert_eq!(fresh.len(), 25);
    let vis = tracks.visible();
    for q in &fresh {
        assert_eq!(q.frame, 2);
        for n in (0..tracks.points).filter(|n| vis[n * 3 + 2]) {
            let i = n * 3 + 2;
            let d = ((tracks.tracks[2 * i] - q.x).powi(2)
                + (tracks.tracks[2 * i + 1] - q.y).powi(2))
            .sqrt();
            assert!(
                d >= options.min_distance,
                "a new corner {d} px from live track {n}"
            );
        }
    }
}
