//! Loop linking by guided matching (`sfm::link`) on the synthetic loop,
//! against the ground truth: tracks seen only on its first frames are found
//! again where the path comes back, at the true positions even where the
//! poses put them pixels off, never where a nearer surface hides them, and
//! nowhere in frames that show something else.

use glam::{DMat3, DVec2, DVec3};
use splatting_tapir::eval::tracks::ground_truth;
use splatting_tapir::geometry::camera::sample_depth;
use splatting_tapir::geometry::{DepthMap, Pose};
use splatting_tapir::sfm::link::{LinkOptions, LinkPlan, LinkReport, LinkScene};
use splatting_tapir::synth::{self, SceneKind, SynthOptions};
use splatting_tapir::track::klt::anchor::Grey;
use splatting_tapir::track::klt::{corner_queries, CornerOptions};
use splatting_tapir::track::points::{Observation, VisibleTracks};
use splatting_tapir::track::Clip;

use crate::common::ctx;

/// What one linking found: its report, each link's error against the
/// truth (`None` where the truth has the point hidden) and its frame.
struct Linked {
    report: LinkReport,
    errors: Vec<Option<f64>>,
    frames: Vec<usize>,
}

#[test]
fn tracks_are_found_again_where_a_loop_comes_back() {
    // 40 frames of 320x240, 10° a frame over 1.1 turns: frames 35..39
    // come back to where frames 0..4 were, 9 to 14 cm out and up.
    let options = SynthOptions {
        scene: SceneKind::Loop,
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
    let grey: Vec<Option<Grey>> = frames.iter().map(|f| Some(Grey::of(f))).collect();
    let clip = Clip::new(frames).unwrap();
    let queries = corner_queries(ctx(), &clip, &[0], 400, &CornerOptions::default()).unwrap();
    let truth = ground_truth(&queries, &depths, &path.poses, &camera, 0.03);
    let t = options.frames;
    // The tracks as a tracker would leave them: frames 0..=2 only, at
    // the truth, and each one's world point.
    let mut visible = VisibleTracks {
        frames: vec![Vec::new(); t],
        tracks: queries.len(),
    };
    let mut points = Vec::new();
    for (n, q) in queries.iter().enumerate() {
        let pixel = DVec2::new(q.x as f64 - 0.5, q.y as f64 - 0.5);
        let d0 = &depths[0];
        let Some(z) = sample_depth(&d0.data, d0.width, d0.height, pixel) else {
            continue;
        };
        let p = camera.lift(pixel, z).unwrap();
        let pose = path.poses[0];
        points.push((n as u32, pose.rotation * p + pose.translation));
        for f in 0..3 {
            if truth.visible[n * t + f] {
                let [x, y] = truth.positions[n * t + f];
                visible.frames[f].push(Observation {
                    track: n as u32,
                    x: x as f32,
                    y: y as f32,
                });
            }
        }
    }
    let depth_of = |f: usize| Ok::<_, ()>(Some((depths[f].clone(), 1.0)));
    let link = |poses: &[Pose], grey: &[Option<Grey>], with_depth: bool| -> Linked {
        let posed: Vec<(usize, Pose)> = poses.iter().copied().enumerate().collect();
        let scene = LinkScene {
            visible: &visible,
            poses: &posed,
            points: &points,
            camera: &camera,
        };
        let o = LinkOptions::default();
        let plan = if with_depth {
            LinkPlan::new(&scene, depth_of, &o).unwrap()
        } else {
            LinkPlan::new(&scene, |_| Ok::<_, ()>(None), &o).unwrap()
        };
        let (links, report) = plan.align(grey, &camera, &o);
        let mut errors = Vec::new();
        let mut frames = Vec::new();
        for (f, obs) in links.iter().enumerate() {
            for l in obs {
                let i = l.track as usize * t + f;
                let [x, y] = truth.positions[i];
                errors.push(truth.visible[i].then(|| (l.x as f64 - x).hypot(l.y as f64 - y)));
                frames.push(f);
            }
        }
        Linked {
            report,
            errors,
            frames,
        }
    };
    let summary = |name: &str, l: &Linked| -> (f64, f64, usize) {
        let mut e: Vec<f64> = l.errors.iter().flatten().copied().collect();
        e.sort_by(f64::total_cmp);
        let hidden = l.errors.iter().filter(|e| e.is_none()).count();
        let (median, p95) = (e[e.len() / 2], e[e.len() * 95 / 100]);
        eprintln!(
            "{name}: {:?}; error against the truth median {median:.4} px, p95 {p95:.4} px, \
             {hidden} on hidden points",
            l.report
        );
        (median, p95, hidden)
    };
    // Exact poses.
    // Measured (lavapipe's corners, 2026-12-24): exact poses 1,296 links,
    // error median 0.097 px, p95 0.56 px, 2 on points the truth has hidden
    // (within 3 % of a nearer surface); drifted 1,265, 0.104 / 0.61 px, 4;
    // without the depth map 1,302, 0.097 / 0.56 px, 7. Bounds about 3x.
    let bounds = |median: f64, p95: f64| median < 0.3 && p95 < 1.8;
    let exact = link(&path.poses, &grey, true);
    let (median, p95, hidden) = summary("exact poses", &exact);
    assert!(exact.report.linked >= 1000, "{:?}", exact.report);
    // Only where the path comes back (frames 3..=12 are too near the
    // tracks' own, 13..=29 face elsewhere).
    assert!(exact.frames.iter().all(|&f| f >= 30));
    assert!(bounds(median, p95) && hidden <= 10);
    // The poses as a drifted solve leaves them: from frame 20 on turned by
    // 1° about the vertical through the orbit's centre, which moves the
    // predictions by about 3 px. The links land at the truth all the same.
    let turn = DMat3::from_rotation_y(1.0f64.to_radians());
    let centre = DVec3::new(0.2, 0.0, 0.0);
    let drifted: Vec<Pose> = path
        .poses
        .iter()
        .enumerate()
        .map(|(f, p)| match f {
            0..20 => *p,
            _ => Pose {
                rotation: turn * p.rotation,
                translation: centre + turn * (p.translation - centre),
            },
        })
        .collect();
    let off = link(&drifted, &grey, true);
    let (median, p95, hidden) = summary("drifted poses", &off);
    assert!(off.report.median_offset_px > 2.0, "{:?}", off.report);
    assert!(off.report.linked >= 1000, "{:?}", off.report);
    assert!(bounds(median, p95) && hidden <= 12);
    // Without a depth map nothing is held back as hidden, and the
    // alignment's checks alone keep the wrong ones out.
    let blind = link(&path.poses, &grey, false);
    let (median, p95, hidden) = summary("no depth map", &blind);
    assert_eq!(blind.report.occluded, 0);
    assert!(blind.report.linked >= 1000, "{:?}", blind.report);
    assert!(bounds(median, p95) && hidden <= 20);
    // The revisit's frames replaced by frames of the other side of the
    // loop: nothing there is the tracks' points, and nothing is linked.
    let mut swapped = grey.clone();
    for (f, g) in swapped.iter_mut().enumerate().skip(30) {
        *g = Some(Grey::of(&clip.frames()[f - 15]));
    }
    let wrong = link(&path.poses, &swapped, true);
    eprintln!("other frames: {:?}", wrong.report);
    assert!(
        wrong.report.candidates >= 1000 && wrong.report.linked == 0,
        "{:?}",
        wrong.report
    );
}
