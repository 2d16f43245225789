//! The GPU projection and its backward pass: against the CPU reference,
//! gsplat's autograd gradients, and central finite differences in f64.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use splatting_tapir::geometry::{ImageSize, Pose};
use splatting_tapir::gpu::Tensor;
use splatting_tapir::splat::project::{
    project, project_backward, PROJECTED_STRIDE, V_PROJECTED_STRIDE,
};
use splatting_tapir::splat::reference::{self, Projected};
use splatting_tapir::splat::{HostSplats, RenderOptions, SplatCamera, Splats};

use super::{rel_max, Fixture};
use crate::common::ctx;

fn gpu_projected(data: &[f32], i: usize) -> Projected {
    let p = &data[i * PROJECTED_STRIDE..(i + 1) * PROJECTED_STRIDE];
    let d = |k: usize| p[k] as f64;
    Projected {
        mean2d: [d(0), d(1)],
        depth: d(2),
        conic: [d(3), d(4), d(5)],
        opacity: d(6),
        color: [d(7), d(8), d(9)],
        radius: [p[10] as i32, p[11] as i32],
    }
}

fn check_against_reference(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: &RenderOptions,
    what: &str,
) {
    let want = reference::project(splats, camera, options);
    let gpu = Splats::upload(ctx(), splats).unwrap();
    let out = project(ctx(), &gpu, camera, options).unwrap();
    let data = out.projected.to_vec(ctx()).unwrap();
    let counts = out.tile_counts.to_u32_vec(ctx()).unwrap();
    let keys = out.depth_keys.to_u32_vec(ctx()).unwrap();
    let tiles = [
        camera.size.width.div_ceil(16) as u32,
        camera.size.height.div_ceil(16) as u32,
    ];
    let mut visible = 0;
    let (mut boxed, mut reached) = (0, 0);
    for (i, w) in want.iter().enumerate() {
        let g = gpu_projected(&data, i);
        assert_eq!(g.radius, w.radius, "{what}: radius of splat {i}");
        if !w.visible() {
            assert_eq!(counts[i], 0, "{what}: culled splat {i} has tiles");
            assert_eq!(keys[i], u32::MAX);
            continue;
        }
        visible += 1;
        let r = w.tile_range(tiles);
        boxed += (r[1] - r[0]) * (r[3] - r[2]);
        reached += counts[i];
        assert_eq!(
            counts[i] as usize,
            w.tiles(tiles, options.alpha_threshold).len(),
            "{what}: tiles of {i}"
        );
        // The key is the GPU depth's bits (f32 rounding may differ from the f64 reference by an ulp).
        assert_eq!(keys[i], (g.depth as f32).to_bits());
        assert!(
            (g.depth - w.depth).abs() <= 1e-5 + 1e-6 * w.depth.abs(),
            "{what}: depth {i}"
        );
        assert!(
            rel_max(&g.mean2d, &w.mean2d, 1.0) < 2e-5,
            "{what}: mean {i}"
        );
        assert!(
            rel_max(&g.conic, &w.conic, 1e-3) < 1e-3,
            "{what}: conic {i} {:?} {:?}",
            g.conic,
            w.conic
        );
        assert!((g.opacity - w.opacity).abs() < 1e-5, "{what}: opacity {i}");
        assert!(
            rel_max(&g.color, &w.color, 1.0) < 1e-5,
            "{what}: colour {i}"
        );
    }
    assert!(visible > 0, "{what}: nothing visible");
    eprintln!("{what}: {reached} of the boxes' {boxed} tiles reached");
    assert!(reached <= boxed, "{what}: more tiles than the boxes hold");
    if options.alpha_threshold > 0.0 {
        // The ellipse test drops tiles of every scene here (measured: see
        // the printed counts); one that drops none binds boxes again.
        assert!(
            reached < boxed,
            "{what}: no tile outside an ellipse dropped"
        );
    }
}

#[test]
fn projection_matches_the_reference_on_gsplats_scenes() {
    for (name, antialiased) in [
        ("projection_pinhole", false),
        ("projection_antialiased", true),
    ] {
        let fx = Fixture::load(name);
        let options = RenderOptions {
            antialiased,
            ..RenderOptions::default()
        };
        check_against_reference(&fx.splats(), &fx.camera(), &options, name);
    }
}

/// A random scene in front of a camera, SH degree 3 with view-dependent colour.
pub(crate) fn random_scene(n: usize, seed: u64) -> (HostSplats, SplatCamera) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut s = HostSplats {
        sh_degree: 3,
        ..Default::default()
    };
    for _ in 0..n {
        let z = rng.random_range(2.0..6.0f32);
        s.means.push([
            rng.random_range(-0.6..0.6) * z,
            rng.random_range(-0.45..0.45) * z,
            z,
        ]);
        s.log_scales.push([
            rng.random_range(-3.5..-1.5),
            rng.random_range(-3.5..-1.5),
            rng.random_range(-3.5..-1.5),
        ]);
        s.quats.push([
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ]);
        s.opacity_logits.push(rng.random_range(-2.0..3.0));
        for k in 0..16 {
            for _ in 0..3 {
                let scale = if k == 0 { 1.0 } else { 0.3 };
                s.sh.push(rng.random_range(-1.0..1.0) * scale);
            }
        }
    }
    let pose = Pose::look_at(
        DVec3::new(0.3, -0.2, -0.5),
        DVec3::new(0.0, 0.0, 4.0),
        DVec3::new(0.0, -1.0, 0.0),
    );
    let intrinsics = splatting_tapir::geometry::Camera {
        width: 80,
        height: 60,
        fx: 70.0,
        fy: 72.0,
        cx: 39.5,
        cy: 29.5,
        distortion: Default::default(),
    };
    let mut camera = SplatCamera::from_camera(&intrinsics, &pose);
    camera.size = ImageSize::new(80, 60);
    (s, camera)
}

#[test]
fn projection_matches_the_reference_with_view_dependent_colour() {
    let (splats, camera) = random_scene(300, 5);
    for degree in [0, 1, 3] {
        let options = RenderOptions {
            sh_degree: Some(degree),
            ..RenderOptions::default()
        };
        check_against_reference(&splats, &camera, &options, &format!("degree {degree}"));
    }
}

#[test]
fn projection_backward_matches_gsplat_autograd() {
    for (name, antialiased) in [
        ("projection_pinhole", false),
        ("projection_antialiased", true),
    ] {
        let fx = Fixture::load(name);
        let splats = fx.splats();
        let camera = fx.camera();
        let options = RenderOptions {
            antialiased,
            ..RenderOptions::default()
        };
        let n = splats.len();
        let gpu = Splats::upload(ctx(), &splats).unwrap();
        let out = project(ctx(), &gpu, &camera, &options).unwrap();
        let projected = out.projected.to_vec(ctx()).unwrap();
        let (v2, vd, vc) = (fx.get("v_means2d"), fx.get("v_depths"), fx.get("v_conics"));
        let mut v = vec![0f32; n * V_PROJECTED_STRIDE];
        for i in 0..n {
            let row = &mut v[i * V_PROJECTED_STRIDE..(i + 1) * V_PROJECTED_STRIDE];
            row[0] = v2[2 * i] as f32;
            row[1] = v2[2 * i + 1] as f32;
            row[2..5].copy_from_slice(&[
                vc[3 * i] as f32,
                vc[3 * i + 1] as f32,
                vc[3 * i + 2] as f32,
            ]);
            if antialiased {
                // gsplat's cotangent is on the compensation; ours on the
                // compensated opacity sigmoid(l) * comp.
                row[5] = (fx.get("v_compensations")[i] / fx.get("opacities")[i]) as f32;
            }
            row[9] = vd[i] as f32;
        }
        let vt = Tensor::from_slice(ctx(), &v, &[n, V_PROJECTED_STRIDE]).unwrap();
        let grads = project_backward(ctx(), &gpu, &camera, &options, &out, &vt).unwrap();
        let (gm, gq, gl) = (
            grads.means.to_vec(ctx()).unwrap(),
            grads.quats.to_vec(ctx()).unwrap(),
            grads.log_scales.to_vec(ctx()).unwrap(),
        );
        let radii = fx.get("radii");
        let mut compared = 0;
        for i in 0..n {
            let ours = gpu_projected(&projected, i).visible();
            let theirs = radii[2 * i] > 0.0 && radii[2 * i + 1] > 0.0;
            if !(ours && theirs) {
                continue;
            }
            compared += 1;
            let f = |g: &[f32], w: usize| -> Vec<f64> {
                g[w * i..w * (i + 1)].iter().map(|&x| x as f64).collect()
            };
            for (what, got, want, w) in [
                ("means", f(&gm, 3), fx.get("grad_means"), 3),
                ("quats", f(&gq, 4), fx.get("grad_quats"), 4),
                ("log_scales", f(&gl, 3), fx.get("grad_log_scales"), 3),
            ] {
                let want = &want[w * i..w * (i + 1)];
                let e = rel_max(&got, want, 1e-3);
                assert!(
                    e < 2e-3,
                    "{name} {what} of splat {i}: {got:?} vs {want:?} ({e})"
                );
            }
        }
        assert!(compared > 40, "{name}: only {compared} splats compared");
    }
}

/// Σ v · (mean2d, conic, opacity, colour, depth) from the f64 reference.
fn projected_loss(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: &RenderOptions,
    v: &[f64],
) -> f64 {
    reference::project(splats, camera, options)
        .iter()
        .enumerate()
        .filter(|(_, p)| p.visible())
        .map(|(i, p)| {
            let v = &v[i * V_PROJECTED_STRIDE..(i + 1) * V_PROJECTED_STRIDE];
            v[0] * p.mean2d[0]
                + v[1] * p.mean2d[1]
                + v[2] * p.conic[0]
                + v[3] * p.conic[1]
                + v[4] * p.conic[2]
                + v[5] * p.opacity
                + v[6] * p.color[0]
                + v[7] * p.color[1]
                + v[8] * p.color[2]
                + v[9] * p.depth
        })
        .sum()
}

#[test]
fn projection_backward_matches_finite_differences() {
    for antialiased in [false, true] {
        let (splats, camera) = random_scene(24, 9);
        let options = RenderOptions {
            antialiased,
            ..RenderOptions::default()
        };
        let n = splats.len();
        let mut rng = rand::rngs::StdRng::seed_from_u64(10);
        let v: Vec<f64> = (0..n * V_PROJECTED_STRIDE)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let vf: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        let gpu = Splats::upload(ctx(), &splats).unwrap();
        let out = project(ctx(), &gpu, &camera, &options).unwrap();
        let vt = Tensor::from_slice(ctx(), &vf, &[n, V_PROJECTED_STRIDE]).unwrap();
        let grads = project_backward(ctx(), &gpu, &camera, &options, &out, &vt).unwrap();
        let got: Vec<Vec<f32>> = grads
            .params()
            .iter()
            .map(|t| t.to_vec(ctx()).unwrap())
            .collect();
        // Central differences of every parameter of every splat.
        let eps = 1e-3f32;
        for (p, name) in ["means", "log_scales", "quats", "opacity_logits", "sh"]
            .iter()
            .enumerate()
        {
            let mut fd = Vec::new();
            for j in 0..got[p].len() {
                let mut plus = splats.clone();
                let mut minus = splats.clone();
                for (s, d) in [(&mut plus, eps), (&mut minus, -eps)] {
                    match p {
                        0 => s.means[j / 3][j % 3] += d,
                        1 => s.log_scales[j / 3][j % 3] += d,
                        2 => s.quats[j / 4][j % 4] += d,
                        3 => s.opacity_logits[j] += d,
                        _ => s.sh[j] += d,
                    }
                }
                let lp = projected_loss(&plus, &camera, &options, &v);
                let lm = projected_loss(&minus, &camera, &options, &v);
                fd.push((lp - lm) / (2.0 * eps as f64));
            }
            let g: Vec<f64> = got[p].iter().map(|&x| x as f64).collect();
            let dot: f64 = g.iter().zip(&fd).map(|(a, b)| a * b).sum();
            let (ng, nf) = (
                g.iter().map(|a| a * a).sum::<f64>().sqrt(),
                fd.iter().map(|a| a * a).sum::<f64>().sqrt(),
            );
            let diff = g
                .iter()
                .zip(&fd)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(nf > 0.0, "{name}: no gradient");
            assert!(
                diff / nf <= 1e-3 && dot / (ng * nf) >= 0.999,
                "{name} (antialiased {antialiased}): relative L2 {:.2e}, cosine {:.6}",
                diff / nf,
                dot / (ng * nf)
            );
        }
    }
}

/// The SH colour's backward on the GPU against gsplat's autograd
/// (`sh_0` … `sh_3`: 32 directions each, `spherical_harmonics` of gsplat
/// 1.5.3): the coefficients' gradient, and the direction's, which reaches the
/// mean. Each direction d gets a camera at the origin looking along it and
/// the splat 5 units out, so the view direction is d; the GPU's gradient of
/// the mean is then the unit direction's tangential gradient over 5.
#[test]
fn sh_backward_matches_gsplat() {
    for degree in 0..=3usize {
        let fx = Fixture::load(&format!("sh_{degree}"));
        let (dirs, coeffs, v_colors) = (fx.get("dirs"), fx.get("coeffs"), fx.get("v_colors"));
        let (grad_coeffs, grad_dirs) = (fx.get("grad_coeffs"), fx.get("grad_dirs"));
        let rendered = fx.get("colors_rendered");
        let k = (degree + 1) * (degree + 1);
        let (mut got_c, mut want_c, mut got_d, mut want_d) = (vec![], vec![], vec![], vec![]);
        for i in 0..dirs.len() / 3 {
            // gsplat's function has no clamp; ours is max(SH + 0.5, 0).
            if (0..3).any(|c| rendered[3 * i + c] <= 0.0) {
                continue;
            }
            let raw = DVec3::new(dirs[3 * i], dirs[3 * i + 1], dirs[3 * i + 2]);
            let d = raw.normalize();
            let up = if d.y.abs() < 0.9 { DVec3::Y } else { DVec3::X };
            let x = up.cross(d).normalize();
            let rotation = glam::DMat3::from_cols(x, d.cross(x), d).transpose();
            let camera = SplatCamera {
                size: ImageSize::new(64, 64),
                fx: 60.0,
                fy: 60.0,
                cx: 32.0,
                cy: 32.0,
                rotation,
                translation: DVec3::ZERO,
            };
            let mean = 5.0 * d;
            let host = HostSplats {
                means: vec![[mean.x as f32, mean.y as f32, mean.z as f32]],
                log_scales: vec![[-2.0; 3]],
                quats: vec![[1.0, 0.0, 0.0, 0.0]],
                opacity_logits: vec![0.0],
                sh_degree: degree,
                sh: coeffs[i * k * 3..(i + 1) * k * 3]
                    .iter()
                    .map(|&v| v as f32)
                    .collect(),
            };
            let options = RenderOptions {
                sh_degree: Some(degree),
                ..RenderOptions::default()
            };
            let splats = Splats::upload(ctx(), &host).unwrap();
            let projection = project(ctx(), &splats, &camera, &options).unwrap();
            let mut v = vec![0f32; V_PROJECTED_STRIDE];
            for c in 0..3 {
                v[6 + c] = v_colors[3 * i + c] as f32;
            }
            let v = Tensor::from_slice(ctx(), &v, &[1, V_PROJECTED_STRIDE]).unwrap();
            let g = project_backward(ctx(), &splats, &camera, &options, &projection, &v).unwrap();
            got_c.extend(g.sh.to_vec(ctx()).unwrap().iter().map(|&v| v as f64));
            want_c.extend_from_slice(&grad_coeffs[i * k * 3..(i + 1) * k * 3]);
            let gm = g.means.to_vec(ctx()).unwrap();
            let want = DVec3::new(grad_dirs[3 * i], grad_dirs[3 * i + 1], grad_dirs[3 * i + 2]);
            // gsplat's dirs are not unit: its gradient is the unit
            // direction's tangential gradient over |dirs|.
            let tangential = (want - d * d.dot(want)) * raw.length() / 5.0;
            got_d.extend(gm.iter().map(|&v| v as f64));
            want_d.extend([tangential.x, tangential.y, tangential.z]);
        }
        let used = got_c.len() / (k * 3);
        assert!(used >= 8, "degree {degree}: {used} unclamped colours");
        let e_c = rel_max(&got_c, &want_c, 1e-6);
        eprintln!("degree {degree}: {used} directions, coefficients {e_c:.2e}");
        // Measured: at most 1.1e-7 of the largest (f32 against f32).
        assert!(
            e_c < 1e-6,
            "degree {degree}: coefficient gradients differ by {e_c:.2e}"
        );
        if degree > 0 {
            let e_d = rel_max(&got_d, &want_d, 1e-6);
            eprintln!("degree {degree}: directions {e_d:.2e}");
            // Measured: at most 9.0e-8.
            assert!(
                e_d < 5e-7,
                "degree {degree}: direction gradients differ by {e_d:.2e}"
            );
        }
    }
}
