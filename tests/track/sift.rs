//! SIFT (`track::sift`) against OpenCV's on a dead-leaves picture (the
//! fixture of tools/sift_fixtures.py, OpenCV 5.0.0), and its matches
//! (`sfm::matches`) across a rotation and a change of scale.

use splatting_tapir::sfm::matches::match_descriptors;
use splatting_tapir::track::sift::{sift, SiftOptions};

use crate::common::Fixture;

/// The fixture's grey picture as an RGB image (r = g = b).
fn picture() -> image::RgbImage {
    let fx = Fixture::load_from("sift", "dead_leaves");
    let (shape, v) = &fx.tensors["image"];
    let (h, w) = (shape[0], shape[1]);
    image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let g = v[y as usize * w + x as usize] as u8;
        image::Rgb([g, g, g])
    })
}

#[test]
fn sift_finds_opencvs_keypoints_and_descriptors() {
    let fx = Fixture::load_from("sift", "dead_leaves");
    let (kshape, kv) = &fx.tensors["keypoints"];
    let (_, dv) = &fx.tensors["descriptors"];
    let k = kshape[0];
    let (ours, desc) = sift(&picture(), &SiftOptions::default());
    // Each of OpenCV's keypoints, against ours at the same place and scale
    // (one place can carry several orientations: the nearest angle).
    let mut found = 0;
    let (mut dpos, mut dsize, mut dangle, mut cosines) = (vec![], vec![], vec![], vec![]);
    for i in 0..k {
        let (x, y, size, angle) = (kv[4 * i], kv[4 * i + 1], kv[4 * i + 2], kv[4 * i + 3]);
        // OpenCV's angle is clockwise, ours counter-clockwise.
        let theirs = (360.0 - angle).rem_euclid(360.0);
        let best = ours
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                (o.x as f64 - x).hypot(o.y as f64 - y) < 0.5
                    && ((2.0 * o.sigma as f64) / size - 1.0).abs() < 0.1
            })
            .map(|(j, o)| {
                let d = (o.angle.to_degrees() as f64 - theirs).rem_euclid(360.0);
                (j, d.min(360.0 - d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((j, da)) = best else { continue };
        found += 1;
        let o = &ours[j];
        dpos.push((o.x as f64 - x).hypot(o.y as f64 - y));
        dsize.push(((2.0 * o.sigma as f64) / size - 1.0).abs());
        dangle.push(da);
        let cv = &dv[128 * i..128 * (i + 1)];
        let norm = cv.iter().map(|v| v * v).sum::<f64>().sqrt();
        cosines.push(
            cv.iter()
                .zip(desc[j].iter())
                .map(|(a, b)| a * *b as f64)
                .sum::<f64>()
                / norm,
        );
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let (max_p, max_s, max_a) = (max(&dpos), max(&dsize), max(&dangle));
    let share = found as f64 / k as f64;
    let (p, s, a, c) = (
        median(&mut dpos),
        median(&mut dsize),
        median(&mut dangle),
        median(&mut cosines),
    );
    let worst_cos = cosines[0];
    eprintln!(
        "OpenCV {k} keypoints, ours {}; {found} of OpenCV's found ({:.1} %): median position \
         {p:.2e} px (worst {max_p:.2e}), size {s:.2e} (worst {max_s:.2e}), angle {a:.2e}° \
         (worst {max_a:.2e}), descriptor cosine {c:.7} (lowest {worst_cos:.7})",
        ours.len(),
        100.0 * share,
    );
    // Measured (2026-12-24): all 127 found, 4 more of ours; positions
    // 2.1e-4 px median, 7.2e-3 px worst; sizes 8.3e-5 / 5.8e-4 relative;
    // angles 1.7e-4° / 0.16°; descriptor cosine lowest 0.99997. Bounds
    // about 3-5x.
    assert_eq!(found, k, "OpenCV's keypoints not found");
    assert!(ours.len() <= k + 12, "{} keypoints against {k}", ours.len());
    assert!(p < 1e-3 && max_p < 0.03, "positions {p} / {max_p} px");
    assert!(s < 5e-4 && max_s < 3e-3, "sizes {s} / {max_s}");
    assert!(a < 1e-3 && max_a < 0.5, "angles {a} / {max_a}°");
    assert!(1.0 - worst_cos < 1e-4, "descriptor cosine {worst_cos}");
}

/// The picture turned by 30° and scaled by 0.8 about its centre: the
/// mutual ratio-test matches are where the transform puts them.
#[test]
fn sift_matches_follow_a_rotation_and_a_change_of_scale() {
    let a = picture();
    let (w, h) = (a.width() as f64, a.height() as f64);
    let (th, sc) = (30f64.to_radians(), 0.8);
    let (c, sn) = (th.cos() * sc, th.sin() * sc);
    let centre = (0.5 * (w - 1.0), 0.5 * (h - 1.0));
    // b(x) = a(T⁻¹ x), T x = R s (x − c) + c.
    let to_b = |x: f64, y: f64| {
        let (dx, dy) = (x - centre.0, y - centre.1);
        (c * dx - sn * dy + centre.0, sn * dx + c * dy + centre.1)
    };
    let b = image::RgbImage::from_fn(a.width(), a.height(), |x, y| {
        let (dx, dy) = (x as f64 - centre.0, y as f64 - centre.1);
        let det = c * c + sn * sn;
        let (u, v) = (
            (c * dx + sn * dy) / det + centre.0,
            (-sn * dx + c * dy) / det + centre.1,
        );
        let sample = splatting_tapir::geometry::camera::sample_rgb(&a, glam::DVec2::new(u, v));
        let g = sample.map_or(128.0, |s| s[0]).round().clamp(0.0, 255.0) as u8;
        image::Rgb([g, g, g])
    });
    let o = SiftOptions::default();
    let (ka, da) = sift(&a, &o);
    let (kb, db) = sift(&b, &o);
    let matches = match_descriptors(&da, &db, 0.8);
    let errors: Vec<f64> = matches
        .iter()
        .map(|&(i, j)| {
            let (p, q) = (&ka[i as usize], &kb[j as usize]);
            let (x, y) = to_b(p.x as f64, p.y as f64);
            (q.x as f64 - x).hypot(q.y as f64 - y)
        })
        .collect();
    let good = errors.iter().filter(|&&e| e < 1.5).count();
    let scale: Vec<f64> = matches
        .iter()
        .map(|&(i, j)| kb[j as usize].sigma as f64 / ka[i as usize].sigma as f64)
        .collect();
    let mut sorted = scale.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "{} and {} keypoints, {} matches, {good} within 1.5 px of the transform, scale ratio          median {:.3}",
        ka.len(),
        kb.len(),
        matches.len(),
        sorted[sorted.len() / 2]
    );
    // Measured (2026-12-24): 90 matches, 87 within 1.5 px, scale 0.811.
    let median_scale = sorted[sorted.len() / 2];
    assert!(matches.len() >= 60, "{} matches", matches.len());
    assert!(
        good * 10 >= matches.len() * 9,
        "{good} of {} right",
        matches.len()
    );
    assert!((median_scale - 0.8).abs() < 0.03, "scale {median_scale}");
}
