//! KLT's drift correction (`track::klt::anchor`): an affine warp with a
//! gain and bias recovered exactly from a start LK left off, a window with
//! nothing in common lost, and on a synthetic orbit the tracks' error
//! against the ground truth held where plain LK's grows with every frame,
//! also while the exposure swings.

use splatting_tapir::eval::tracks::ground_truth;
use splatting_tapir::geometry::DepthMap;
use splatting_tapir::synth::{self, SceneKind, SynthOptions};
use splatting_tapir::track::klt::anchor::{refine_to_anchors, AnchorOptions, Grey};
use splatting_tapir::track::klt::{corner_queries, CornerOptions, Klt, KltOptions};
use splatting_tapir::track::{Clip, PointTracker};

use crate::common::ctx;

/// A smooth texture with detail at several scales, 0..255.
fn texture(x: f64, y: f64) -> f64 {
    let v = (0.21 * x + 0.05 * y).sin()
        + (0.13 * y - 0.07 * x).cos()
        + 0.6 * (0.37 * x + 0.29 * y).sin()
        + 0.4 * (0.17 * x - 0.23 * y).cos();
    128.0 + 25.0 * v
}

fn image(size: u32, f: impl Fn(f64, f64) -> f64) -> image::RgbImage {
    image::RgbImage::from_fn(size, size, |x, y| {
        let v = f(x as f64, y as f64).round().clamp(0.0, 255.0) as u8;
        image::Rgb([v, v, v])
    })
}

#[test]
fn an_affine_warp_with_gain_and_bias_is_recovered_from_where_lk_left_it() {
    // Frame 1 is frame 0 seen rotated by 12°, scaled by 1.15 and sheared
    // about a point, brighter by a gain of 1.25 and darker by 30 levels.
    let (c0, c1) = ([60.0f64, 64.0], [66.3f64, 58.7]);
    let (th, s, sh) = (12f64.to_radians(), 1.15, 0.08);
    let a = [
        [s * th.cos(), -s * th.sin() + sh],
        [s * th.sin(), s * th.cos()],
    ];
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    let inv = [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ];
    let f0 = image(128, texture);
    let f1 = image(128, |x, y| {
        let (dx, dy) = (x - c1[0], y - c1[1]);
        let u = c0[0] + inv[0][0] * dx + inv[0][1] * dy;
        let v = c0[1] + inv[1][0] * dx + inv[1][1] * dy;
        1.25 * texture(u, v) - 30.0
    });
    let noise = image(128, |x, y| {
        let h = ((x as u64 * 7919 + y as u64 * 104729) ^ 0x5bd1e995) % 251;
        h as f64
    });
    let grey: Vec<Grey> = [&f0, &f1, &noise].into_iter().map(Grey::of).collect();
    // LK left the point 0.8 px right and 0.6 px up of the truth.
    let mut pos = vec![
        [c0[0] as f32, c0[1] as f32],
        [c1[0] as f32 + 0.8, c1[1] as f32 - 0.6],
        [c1[0] as f32 + 0.8, c1[1] as f32 - 0.6],
    ];
    let mut vis = vec![true; 3];
    let o = AnchorOptions::default();
    let r = refine_to_anchors(&grey, &[0], &mut pos, &mut vis, &o);
    let err = ((pos[1][0] as f64 - c1[0]).hypot(pos[1][1] as f64 - c1[1])) as f32;
    eprintln!("recovered to {err:.4} px; {r:?}");
    assert!(vis[1], "the warped frame must stay tracked");
    // Measured 0.034 px (u8 rounding of the warped frame); a translation-only
    // or gain-free alignment lands 0.15-0.16 px off.
    assert!(err < 0.1, "the warped point is {err} px off");
    // The third frame is noise: lost, its position moved on as LK moved it
    // (here not at all) from the corrected one.
    assert!(!vis[2], "a window with nothing in common must be lost");
    assert_eq!(pos[2], pos[1]);
    assert_eq!((r.aligned, r.lost), (1, 1));
    // A template with no texture is left as LK had it.
    let flat = Grey::of(&image(128, |_, _| 100.0));
    let mut p = vec![[60.0f32, 64.0], [61.0, 65.0]];
    let mut v = vec![true, true];
    let before = p.clone();
    let r = refine_to_anchors(
        &[Grey::of(&image(128, |_, _| 100.0)), flat],
        &[0],
        &mut p,
        &mut v,
        &o,
    );
    assert_eq!((p, v, r.aligned, r.lost), (before, vec![true, true], 0, 0));
}

/// Median error, pixels, of the visible tracked observations at least
/// `min_age` frames from their query, against the ground truth.
fn median_error(
    tracks: &splatting_tapir::track::Tracks,
    truth: &splatting_tapir::eval::tracks::TrackTruth,
    queries: &[splatting_tapir::track::Query],
    min_age: usize,
) -> (f64, usize) {
    let (t, vis) = (tracks.frames, tracks.visible());
    let mut e = Vec::new();
    for (n, q) in queries.iter().enumerate() {
        for f in 0..t {
            let i = n * t + f;
            if f.abs_diff(q.frame) < min_age || !vis[i] || !truth.visible[i] {
                continue;
            }
            let p = truth.positions[i];
            e.push(
                (tracks.tracks[2 * i] as f64 - p[0]).hypot(tracks.tracks[2 * i + 1] as f64 - p[1]),
            );
        }
    }
    e.sort_by(f64::total_cmp);
    (e[e.len() / 2], e.len())
}

#[test]
fn anchored_tracks_do_not_drift_along_an_orbit() {
    // The orbit scene at 320x240, 40 frames (6.75° a frame), corners on
    // frames 0 and 20, plain KLT against anchored KLT.
    let options = SynthOptions {
        scene: SceneKind::Orbit,
        frames: 40,
        width: 320,
        height: 240,
        distortion: false,
        corrupt_depth: false,
    };
    let camera = synth::camera(&options);
    let scene = synth::scene(options.scene);
    let rays = synth::RayTable::new(&camera);
    let path = synth::trajectory(options.scene, options.frames);
    let (frames, depths): (Vec<_>, Vec<DepthMap>) = path
        .poses
        .iter()
        .map(|p| synth::render(&scene, &rays, p))
        .unzip();
    // The same frames as an auto-exposed camera gives them: a gain swinging
    // by ±20 % and a bias by ∓12 levels over 20 frames (3–6 % a frame).
    let exposed: Vec<image::RgbImage> = frames
        .iter()
        .enumerate()
        .map(|(f, im)| {
            let phase = (std::f32::consts::TAU * f as f32 / 20.0).sin();
            let (gain, bias) = (1.0 + 0.2 * phase, -12.0 * phase);
            let mut out = im.clone();
            for p in out.pixels_mut() {
                for c in &mut p.0 {
                    *c = (gain * *c as f32 + bias).round().clamp(0.0, 255.0) as u8;
                }
            }
            out
        })
        .collect();
    let clip = Clip::new(frames).unwrap();
    let plain = Klt::default();
    let queries = corner_queries(ctx(), &clip, &[0, 20], 300, &CornerOptions::default()).unwrap();
    let truth = ground_truth(&queries, &depths, &path.poses, &camera, 0.03);
    let anchored = Klt {
        options: KltOptions {
            anchor: Some(AnchorOptions::default()),
            ..KltOptions::default()
        },
    };
    let a = anchored.track(ctx(), &clip, &queries).unwrap();
    let p = plain.track(ctx(), &clip, &queries).unwrap();
    for age in [1, 5, 10] {
        let (ep, np) = median_error(&p, &truth, &queries, age);
        let (ea, na) = median_error(&a, &truth, &queries, age);
        eprintln!(
            "{age}+ frames from the query: plain {ep:.3} px over {np}, anchored {ea:.3} px over {na}"
        );
    }
    let e = anchored
        .track(ctx(), &Clip::new(exposed).unwrap(), &queries)
        .unwrap();
    let (ee, ne) = median_error(&e, &truth, &queries, 10);
    eprintln!("exposure changing: anchored {ee:.3} px over {ne}, 10+ frames on");
    let (ep, _) = median_error(&p, &truth, &queries, 10);
    let (ea, na) = median_error(&a, &truth, &queries, 10);
    let (e1, _) = median_error(&a, &truth, &queries, 1);
    // Measured (lavapipe, 2026-12-24): plain 1.42 / 2.43 / 3.62 px at 1+ /
    // 5+ / 10+ frames, anchored 0.220 / 0.312 / 0.361 px; 599 anchored
    // observations 10+ frames on, where plain keeps 1,264 (most of them
    // drifted: the affine check ends a track where no warp explains it);
    // with the exposure swinging, 0.336 px over 484. The bounds are about
    // 3x those errors; a translation-only alignment measured 1.99 px, one
    // without gain and bias kept 11 observations under the exposure swing.
    assert!(
        ea < 1.1 && ep > 5.0 * ea,
        "anchored {ea} px against plain {ep} px, 10+ frames on"
    );
    assert!(
        ea < 2.0 * e1,
        "anchored error grows with age: {e1} px at 1+, {ea} px at 10+"
    );
    assert!(
        na > 300,
        "only {na} anchored observations 10+ frames from their query"
    );
    // The gain and bias keep an exposure change from ending tracks or
    // pulling them off (LK's frame-to-frame step itself assumes constant
    // brightness, and copes with these 3–6 % steps).
    assert!(
        ee < 1.0 && ne * 10 > na * 6,
        "exposure changing: {ee} px over {ne} observations (steady: {ea} px over {na})"
    );
}
