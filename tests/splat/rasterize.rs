//! The GPU renderer against the f64 reference, and its backward pass against
//! central finite differences of the reference (cut-offs off, so the render
//! is smooth), between the backward variants, and against gsplat's own
//! compositing gradients (cut-offs on).

use rand::{Rng, SeedableRng};
use splatting_tapir::gpu::Tensor;
use splatting_tapir::splat::reference;
use splatting_tapir::splat::{
    Atomics, HostSplats, Layout, Rasterizer, RenderOptions, SplatCamera, Splats,
};

use super::project::random_scene;
use super::rel_max;
use crate::common::ctx;

fn gpu_render(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: RenderOptions,
    layout: Layout,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let gpu = Splats::upload(ctx(), splats).unwrap();
    let r = Rasterizer {
        layout,
        ..Rasterizer::new(ctx(), options)
    }
    .render(ctx(), &gpu, camera)
    .unwrap();
    let f = |t: &Tensor| {
        t.to_vec(ctx())
            .unwrap()
            .iter()
            .map(|&v| v as f64)
            .collect::<Vec<_>>()
    };
    (f(&r.rgb), f(&r.depth), f(&r.alpha))
}

#[test]
fn render_matches_the_reference() {
    let cases = [(1, 200, [0.0; 3], false), (2, 600, [0.2, 0.5, 0.9], true)];
    for ((seed, n, background, antialiased), layout) in cases
        .into_iter()
        .flat_map(|c| [(c, Layout::PerPixel), (c, Layout::Strips)])
    {
        let (splats, camera) = random_scene(n, seed);
        let options = RenderOptions {
            background,
            antialiased,
            ..RenderOptions::default()
        };
        let want = reference::render(&splats, &camera, &options);
        let (rgb, depth, alpha) = gpu_render(&splats, &camera, options, layout);
        // f32 against f64: a pixel can take a splat right at a cut-off the
        // other way, so compare the error distribution, not only the worst.
        let err: Vec<f64> = rgb
            .iter()
            .zip(&want.rgb)
            .map(|(a, b)| (a - b).abs())
            .collect();
        let mut sorted = err.clone();
        sorted.sort_by(f64::total_cmp);
        let p99 = sorted[sorted.len() * 99 / 100];
        assert!(
            p99 < 1e-4,
            "{layout:?} seed {seed}: 99th percentile colour error {p99}"
        );
        assert!(
            sorted[sorted.len() - 1] < 2e-2,
            "{layout:?} seed {seed}: worst colour error {}",
            sorted[sorted.len() - 1]
        );
        assert!(rel_max(&alpha, &want.alpha, 1.0) < 2e-2);
        let drawn: Vec<usize> = (0..alpha.len()).filter(|&i| want.alpha[i] > 0.5).collect();
        assert!(
            drawn.len() > 100,
            "{layout:?} seed {seed}: the scene covers little"
        );
        let depth_err = drawn
            .iter()
            .map(|&i| (depth[i] - want.depth[i]).abs() / want.depth[i])
            .fold(0.0, f64::max);
        assert!(
            depth_err < 1e-3,
            "{layout:?} seed {seed}: depth error {depth_err}"
        );
        // Not trivially black: a negative control against the background.
        let bg_err = rgb
            .iter()
            .enumerate()
            .map(|(i, v)| (v - background[i % 3] as f64).abs())
            .fold(0.0, f64::max);
        assert!(bg_err > 0.3);
    }
}

#[test]
fn an_empty_or_invisible_scene_renders_the_background() {
    let (mut splats, camera) = random_scene(50, 3);
    // Everything behind the camera.
    for m in &mut splats.means {
        m[2] = -m[2];
    }
    let options = RenderOptions {
        background: [0.25, 0.5, 0.75],
        ..RenderOptions::default()
    };
    for layout in [Layout::PerPixel, Layout::Strips] {
        let (rgb, _, alpha) = gpu_render(&splats, &camera, options, layout);
        assert!(alpha.iter().all(|&a| a == 0.0));
        assert!(rgb.chunks(3).all(|c| c == [0.25, 0.5, 0.75]));
        let empty = HostSplats::default();
        let (rgb, _, _) = gpu_render(&empty, &camera, options, layout);
        assert!(rgb.chunks(3).all(|c| c == [0.25, 0.5, 0.75]));
    }
}

#[test]
fn a_tile_list_longer_than_the_loop_budget_is_composited_in_windows() {
    // 70,000 faint splats on one 16x16 tile: more than llvmpipe's 65,535
    // loop iterations per invocation; a silently cut loop would differ.
    let (mut splats, mut camera) = random_scene(70_000, 4);
    camera.size = splatting_tapir::geometry::ImageSize::new(16, 16);
    camera.cx = 8.0;
    camera.cy = 8.0;
    for (i, m) in splats.means.iter_mut().enumerate() {
        let z = 3.0 + (i % 100) as f32 * 0.01;
        *m = [0.0, 0.0, z];
    }
    for s in &mut splats.log_scales {
        *s = [0.5; 3];
    }
    let camera = {
        let mut c = camera;
        c.rotation = glam::DMat3::IDENTITY;
        c.translation = glam::DVec3::ZERO;
        c
    };
    for l in &mut splats.opacity_logits {
        *l = -11.0; // opacity 1.7e-5
    }
    let options = RenderOptions {
        alpha_threshold: 0.0,
        transmittance_min: 0.0,
        sh_degree: Some(0),
        ..RenderOptions::default()
    };
    let want = reference::render(&splats, &camera, &options);
    for layout in [Layout::PerPixel, Layout::Strips] {
        let (rgb, _, alpha) = gpu_render(&splats, &camera, options, layout);
        assert!(want.alpha.iter().all(|&a| a > 0.3), "the splats do add up");
        assert!(rel_max(&alpha, &want.alpha, 1.0) < 1e-3, "{layout:?} alpha");
        assert!(rel_max(&rgb, &want.rgb, 1.0) < 1e-3, "{layout:?} colour");
    }
    // Both backward layouts over the same two windows, each its own code.
    let variants = [
        (Layout::PerPixel, Atomics::Native),
        (Layout::Strips, Atomics::Native),
    ];
    let out = backward_of(&splats, &camera, options, &variants);
    let e = rel_max(&out[1], &out[0], 1e-6);
    let live = out[0].iter().filter(|&&x| x != 0.0).count();
    eprintln!("{live} gradient values; the strips backward against the per-pixel one: {e:.2e}");
    // Measured 8.3e-7 (the same divisions T / (1 - alpha) in the same
    // order, summed over 32 pixels before the atomics instead of one).
    assert!(e < 5e-6, "the windowed backward passes differ by {e:.2e}");
    assert!(live > 70_000, "only {live} gradient values are not zero");
}

/// The gradients of `variants` for a random upstream gradient.
fn backward_of(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: RenderOptions,
    variants: &[(Layout, Atomics)],
) -> Vec<Vec<f64>> {
    let gpu = Splats::upload(ctx(), splats).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(32);
    let px = camera.size.pixels();
    let v: Vec<f32> = (0..px * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
    let vt = Tensor::from_slice(ctx(), &v, &[px, 5]).unwrap();
    variants
        .iter()
        .map(|&(layout, atomics)| {
            let rast = Rasterizer {
                layout,
                atomics,
                ..Rasterizer::new(ctx(), options)
            };
            let render = rast.render(ctx(), &gpu, camera).unwrap();
            let (_, vp) = rast.backward(ctx(), &gpu, camera, &render, &vt).unwrap();
            vp.to_vec(ctx())
                .unwrap()
                .iter()
                .map(|&x| x as f64)
                .collect()
        })
        .collect()
}

/// Σ v · (rgb, depth, alpha) of the smooth reference render.
fn image_loss(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: &RenderOptions,
    v: &[f64],
) -> f64 {
    let img = reference::render(splats, camera, options);
    let px = img.width * img.height;
    (0..px)
        .map(|i| {
            let c = &img.rgb[3 * i..3 * i + 3];
            v[5 * i] * c[0]
                + v[5 * i + 1] * c[1]
                + v[5 * i + 2] * c[2]
                + v[5 * i + 3] * img.depth[i]
                + v[5 * i + 4] * img.alpha[i]
        })
        .sum()
}

fn smooth() -> RenderOptions {
    RenderOptions {
        alpha_threshold: 0.0,
        transmittance_min: 0.0,
        max_alpha: 1.0,
        background: [0.3, 0.1, 0.6],
        ..RenderOptions::default()
    }
}

/// The 12-splat random scene of the finite-difference tests at 40x30.
fn fd_scene() -> (HostSplats, SplatCamera) {
    let (splats, mut camera) = random_scene(12, 21);
    camera.size = splatting_tapir::geometry::ImageSize::new(40, 30);
    camera.fx *= 0.5;
    camera.fy *= 0.5;
    camera.cx = 20.0;
    camera.cy = 15.0;
    (splats, camera)
}

#[test]
fn render_backward_matches_finite_differences() {
    let (splats, camera) = fd_scene();
    check_finite_differences(&splats, &camera, &smooth());
}

#[test]
fn a_tile_that_ends_early_keeps_the_gradients_of_what_it_took() {
    // Two vast splats of opacity 0.995 across the frame, mid-scene: every
    // pixel takes the first and stops before the second (T would fall to
    // 2.5e-5, under 1e-4, with a factor of 4 to spare for the differences'
    // steps), so each tile's walk starts at the first vast splat, behind
    // the random splats in front of it, and what lies behind it gets no
    // gradient. Starting the walk one splat early or late, or from the
    // wrong pixel's last splat, breaks the front splats' gradients.
    let (mut splats, camera) = fd_scene();
    for z in [4.0, 4.5] {
        splats.means.push([0.0, 0.0, z]);
        splats.log_scales.push([4.0; 3]);
        splats.quats.push([1.0, 0.0, 0.0, 0.0]);
        splats.opacity_logits.push((0.995f32 / 0.005).ln());
        for k in 0..48 {
            splats
                .sh
                .push(if k < 3 { 0.4 - 0.3 * k as f32 } else { 0.0 });
        }
    }
    let options = RenderOptions {
        transmittance_min: 1e-4,
        ..smooth()
    };
    let img = reference::render(&splats, &camera, &options);
    // Every pixel took the first vast splat (alpha 0.995 at its centre).
    assert!(img.alpha.iter().all(|&a| a >= 0.99), "a pixel did not stop");
    check_finite_differences(&splats, &camera, &options);
}

/// The GPU backward of `splats` against central differences of the f64
/// reference render, parameter group by group, for a random upstream
/// gradient.
fn check_finite_differences(splats: &HostSplats, camera: &SplatCamera, options: &RenderOptions) {
    let (splats, camera, options) = (splats.clone(), *camera, *options);
    let n = splats.len();
    let px = 40 * 30;
    let mut rng = rand::rngs::StdRng::seed_from_u64(22);
    let mut v: Vec<f64> = (0..px * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
    // The normalised depth Σ wz / Σ w is ill-conditioned where almost
    // nothing is drawn: its cotangent only where a pixel is covered.
    let coverage = reference::render(&splats, &camera, &options).alpha;
    for (i, a) in coverage.iter().enumerate() {
        if *a < 0.05 {
            v[5 * i + 3] = 0.0;
        }
    }
    let vf: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    let gpu = Splats::upload(ctx(), &splats).unwrap();
    let rast = Rasterizer::new(ctx(), options);
    let render = rast.render(ctx(), &gpu, &camera).unwrap();
    let vt = Tensor::from_slice(ctx(), &vf, &[30, 40, 5]).unwrap();
    let (grads, _) = rast.backward(ctx(), &gpu, &camera, &render, &vt).unwrap();
    let got: Vec<Vec<f32>> = grads
        .params()
        .iter()
        .map(|t| t.to_vec(ctx()).unwrap())
        .collect();
    let eps = 1e-3f32;
    let mut failures = Vec::new();
    for (p, name) in ["means", "log_scales", "quats", "opacity_logits", "sh"]
        .iter()
        .enumerate()
    {
        let len = [3, 3, 4, 1, 48][p] * n;
        let mut fd = Vec::with_capacity(len);
        for j in 0..len {
            let (mut plus, mut minus) = (splats.clone(), splats.clone());
            for (s, d) in [(&mut plus, eps), (&mut minus, -eps)] {
                match p {
                    0 => s.means[j / 3][j % 3] += d,
                    1 => s.log_scales[j / 3][j % 3] += d,
                    2 => s.quats[j / 4][j % 4] += d,
                    3 => s.opacity_logits[j] += d,
                    _ => s.sh[j] += d,
                }
            }
            let lp = image_loss(&plus, &camera, &options, &v);
            let lm = image_loss(&minus, &camera, &options, &v);
            fd.push((lp - lm) / (2.0 * eps as f64));
        }
        let g: Vec<f64> = got[p][..len].iter().map(|&x| x as f64).collect();
        let dot: f64 = g.iter().zip(&fd).map(|(a, b)| a * b).sum();
        let ng = g.iter().map(|a| a * a).sum::<f64>().sqrt();
        let nf = fd.iter().map(|a| a * a).sum::<f64>().sqrt();
        let diff = g
            .iter()
            .zip(&fd)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        eprintln!(
            "{name}: relative L2 {:.2e}, cosine {:.6}",
            diff / nf,
            dot / (ng * nf)
        );
        if std::env::var("FD_DEBUG").is_ok() {
            for j in 0..len.min(24) {
                eprintln!("  {j}: gpu {:.6} fd {:.6}", g[j], fd[j]);
            }
        }
        failures.push((
            name,
            nf > 0.0 && diff / nf <= 1e-3 && dot / (ng * nf) >= 0.999,
        ));
    }
    assert!(failures.iter().all(|f| f.1), "{failures:?}");
}

#[test]
fn every_backward_variant_gives_the_native_atomics_gradients() {
    let (splats, camera) = random_scene(150, 31);
    let variants: Vec<(Layout, Atomics)> = [Layout::PerPixel, Layout::Strips]
        .into_iter()
        .flat_map(|l| {
            [Atomics::Native, Atomics::CompareExchange, Atomics::Subgroup].map(|a| (l, a))
        })
        .collect();
    let out = backward_of(&splats, &camera, RenderOptions::default(), &variants);
    // Same terms, summed in another order.
    for (k, o) in out.iter().enumerate().skip(1) {
        let e = rel_max(o, &out[0], 1e-6);
        eprintln!("{:?}: largest relative difference {e:.2e}", variants[k]);
        // Measured at most 5.3e-7 (summation order only).
        assert!(e < 5e-6, "{:?} differs by {e:.2e}", variants[k]);
    }
    assert!(out[0].iter().any(|&x| x != 0.0));
}

#[test]
fn poison_values_render_finite_and_give_finite_gradients() {
    // Seeded poison: NaN and inf in every parameter, zero and huge scales,
    // splats behind the camera and on the near plane, beside ordinary ones.
    let (mut splats, camera) = random_scene(120, 41);
    let poison = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, 1e30, -1e30];
    for i in 0..splats.len() {
        let v = poison[i % poison.len()];
        match i % 8 {
            0 => splats.means[i][i % 3] = v,
            1 => splats.log_scales[i] = [v; 3],
            2 => splats.quats[i] = [v, 0.0, 0.0, 0.0],
            3 => splats.opacity_logits[i] = v,
            4 => splats.sh[i * 48 + (i % 48)] = v,
            5 => splats.means[i][2] = [-1.0, 0.0, 0.01, 1e-7][i % 4],
            6 => splats.log_scales[i] = [[-60.0; 3], [25.0; 3]][i % 2],
            _ => {}
        }
    }
    let gpu = Splats::upload(ctx(), &splats).unwrap();
    let rast = Rasterizer::new(ctx(), RenderOptions::default());
    let render = rast.render(ctx(), &gpu, &camera).unwrap();
    let rgb = render.rgb.to_vec(ctx()).unwrap();
    assert!(rgb.iter().all(|v| v.is_finite()), "non-finite pixels");
    assert!(render
        .alpha
        .to_vec(ctx())
        .unwrap()
        .iter()
        .all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
    let px = camera.size.pixels();
    let v = Tensor::from_slice(ctx(), &vec![0.1f32; px * 5], &[px, 5]).unwrap();
    let (grads, _) = rast.backward(ctx(), &gpu, &camera, &render, &v).unwrap();
    for (name, g) in ["means", "log_scales", "quats", "opacity", "sh"]
        .iter()
        .zip(grads.params())
    {
        assert!(
            g.to_vec(ctx()).unwrap().iter().all(|x| x.is_finite()),
            "{name}: non-finite gradient"
        );
    }
    // The ordinary splats still draw something.
    assert!(rgb.iter().any(|&x| x > 0.05));
}

/// gsplat's projected splats (`raster_small`: 16 splats, 32x24, its
/// rasterizer ported from RasterizeToPixels3DGSFwd.cu with the training
/// cut-offs on: alpha threshold 1/255, alpha cap 0.999, transmittance floor
/// 1e-4, one capped pair and 12 pixels stopped early) composited by the GPU
/// kernels in both layouts, and the compositing backward against gsplat's
/// own gradients for the same upstream image gradient.
#[test]
fn gpu_compositing_and_its_backward_match_gsplat() {
    use splatting_tapir::splat::project::{Projection, PROJECTED_STRIDE, V_PROJECTED_STRIDE};
    let fx = super::Fixture::load("raster_small");
    let (means2d, conics, colors) = (fx.get("means2d"), fx.get("conics"), fx.get("colors"));
    let (opacities, radii, depths) = (fx.get("opacities"), fx.get("radii"), fx.get("depths"));
    let n = opacities.len();
    let mut camera = fx.camera();
    camera.size = splatting_tapir::geometry::ImageSize::new(32, 24);
    let tiles = [2, 2];
    let mut projected = vec![0f32; n * PROJECTED_STRIDE];
    let mut tile_counts = vec![0u32; n];
    let mut depth_keys = vec![u32::MAX; n];
    for i in 0..n {
        let radius = [radii[2 * i] as i32, radii[2 * i + 1] as i32];
        let row = [
            means2d[2 * i],
            means2d[2 * i + 1],
            depths[i],
            conics[3 * i],
            conics[3 * i + 1],
            conics[3 * i + 2],
            opacities[i],
            colors[3 * i],
            colors[3 * i + 1],
            colors[3 * i + 2],
            radius[0] as f64,
            radius[1] as f64,
        ];
        for (k, v) in row.iter().enumerate() {
            projected[i * PROJECTED_STRIDE + k] = *v as f32;
        }
        if radius[0] > 0 && radius[1] > 0 {
            let r = reference::tile_range([means2d[2 * i], means2d[2 * i + 1]], radius, tiles);
            // Whole boxes, as gsplat bins them: write_isects keeps the
            // tiles the ellipse reaches and fills the rest of each count
            // with the key past the last tile, so the filler runs here too.
            tile_counts[i] = (r[1] - r[0]) * (r[3] - r[2]);
            depth_keys[i] = (depths[i] as f32).to_bits();
        }
    }
    let bg = fx.get("backgrounds");
    let options = RenderOptions {
        background: [bg[0] as f32, bg[1] as f32, bg[2] as f32],
        max_alpha: fx.meta("alpha_max") as f32,
        ..RenderOptions::default()
    };
    // The upstream gradient gsplat's backward took: colours and alpha, no depth.
    let (v_rgb, v_alpha) = (fx.get("v_render_colors"), fx.get("v_render_alphas"));
    let px = camera.size.pixels();
    let v_image: Vec<f32> = (0..px * 5)
        .map(|k| match k % 5 {
            c @ 0..=2 => v_rgb[3 * (k / 5) + c] as f32,
            3 => 0.0,
            _ => v_alpha[k / 5] as f32,
        })
        .collect();
    let v_image = Tensor::from_slice(ctx(), &v_image, &[px, 5]).unwrap();
    let want: Vec<[f64; 9]> = (0..n)
        .map(|i| {
            let g = |name: &str, k: usize, w: usize| fx.get(name)[w * i + k];
            [
                g("grad_means2d", 0, 2),
                g("grad_means2d", 1, 2),
                g("grad_conics", 0, 3),
                g("grad_conics", 1, 3),
                g("grad_conics", 2, 3),
                g("grad_opacities", 0, 1),
                g("grad_colors", 0, 3),
                g("grad_colors", 1, 3),
                g("grad_colors", 2, 3),
            ]
        })
        .collect();
    let flat: Vec<f64> = want.iter().flatten().copied().collect();
    assert!(
        flat.iter().filter(|v| v.abs() > 1e-6).count() > 60,
        "the fixture has gradients"
    );
    // gsplat's projected splats composited by `r`: its colours, alphas, and
    // each splat's (mean2d, conic, opacity, rgb) gradient in gsplat's order.
    let composite = |r: &Rasterizer| {
        let projection = Projection {
            len: n,
            projected: Tensor::from_slice(ctx(), &projected, &[n, PROJECTED_STRIDE]).unwrap(),
            tile_counts: Tensor::from_u32(ctx(), &tile_counts, &[n]).unwrap(),
            depth_keys: Tensor::from_u32(ctx(), &depth_keys, &[n]).unwrap(),
        };
        let render = r.composite(ctx(), projection, &camera).unwrap();
        let f64s = |t: &Tensor| -> Vec<f64> {
            t.to_vec(ctx()).unwrap().iter().map(|&v| v as f64).collect()
        };
        let v = f64s(
            &r.composite_backward(ctx(), &camera, &render, &v_image)
                .unwrap(),
        );
        let grads: Vec<f64> = (0..n)
            .flat_map(|i| (0..9).map(move |k| i * V_PROJECTED_STRIDE + k))
            .map(|j| v[j])
            .collect();
        (f64s(&render.rgb), f64s(&render.alpha), grads)
    };
    for (layout, atomics) in [
        (Layout::PerPixel, Atomics::Native),
        (Layout::Strips, Atomics::Native),
        (Layout::Strips, Atomics::CompareExchange),
    ] {
        let r = Rasterizer {
            layout,
            atomics,
            ..Rasterizer::new(ctx(), options)
        };
        let (rgb, alpha, got) = composite(&r);
        let e_rgb = rel_max(&rgb, fx.get("render_colors"), 1.0);
        let e_alpha = rel_max(&alpha, fx.get("render_alphas"), 1.0);
        let e_grad = rel_max(&got, &flat, 1e-6);
        eprintln!(
            "{layout:?}, {atomics:?} against gsplat: colours {e_rgb:.2e}, alphas {e_alpha:.2e}, \
             gradients {e_grad:.2e} of the largest"
        );
        // Measured: colours 1.2e-7, alphas 1.8e-7, gradients at most 4.1e-7
        // of the largest (f32 both).
        assert!(e_rgb < 1e-6 && e_alpha < 1e-6, "{layout:?} render");
        assert!(
            e_grad < 2e-6,
            "{layout:?}, {atomics:?} gradients differ by {e_grad:.2e}"
        );
    }
    // A negative control: INRIA's cap of 0.99 instead of gsplat's 0.999
    // changes the pairs it caps, and the check sees it.
    let capped = RenderOptions {
        max_alpha: 0.99,
        ..options
    };
    let (_, _, got) = composite(&Rasterizer::new(ctx(), capped));
    let e = rel_max(&got, &flat, 1e-6);
    assert!(e > 1e-4, "the 0.99 cap went unnoticed ({e:.2e})");
}
