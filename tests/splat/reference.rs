//! The f64 CPU renderer against gsplat's reference functions.

use glam::DVec3;
use splatting_tapir::splat::reference::{covariance, project, tile_range};
use splatting_tapir::splat::sh::eval_sh;
use splatting_tapir::splat::RenderOptions;

use super::{rel_max, Fixture};

fn gsplat_options(fx: &Fixture, antialiased: bool) -> RenderOptions {
    RenderOptions {
        near: fx.meta("near_plane") as f32,
        eps2d: fx.meta("eps2d") as f32,
        antialiased,
        ..RenderOptions::default()
    }
}

#[test]
fn projection_matches_gsplat() {
    for (name, antialiased) in [
        ("projection_pinhole", false),
        ("projection_antialiased", true),
    ] {
        let fx = Fixture::load(name);
        let splats = fx.splats();
        let camera = fx.camera();
        let got = project(&splats, &camera, &gsplat_options(&fx, antialiased));
        // 3D covariances, every splat.
        let covars = fx.get("covars");
        for (i, _) in got.iter().enumerate() {
            let c = covariance(splats.quats[i], splats.log_scales[i]);
            let c: Vec<f64> = (0..9).map(|k| c.col(k % 3)[k / 3]).collect();
            let e = rel_max(&c, &covars[9 * i..9 * i + 9], 1e-6);
            assert!(e < 1e-5, "{name} covariance {i}: {e}");
        }
        // Culling as gsplat's CUDA projection (opacity-aware extent).
        let radii = fx.get("radii_cuda");
        let (means2d, depths, conics) = (fx.get("means2d"), fx.get("depths"), fx.get("conics"));
        let mut visible = 0;
        for (i, p) in got.iter().enumerate() {
            let want = [radii[2 * i] as i32, radii[2 * i + 1] as i32];
            assert_eq!(p.radius, want, "{name} radius of splat {i}");
            if !p.visible() {
                continue;
            }
            visible += 1;
            assert!(
                rel_max(&p.mean2d, &means2d[2 * i..2 * i + 2], 1.0) < 1e-5,
                "{name} mean {i}"
            );
            assert!((p.depth - depths[i]).abs() < 1e-5 * depths[i].abs().max(1.0));
            let e = rel_max(&p.conic, &conics[3 * i..3 * i + 3], 1e-6);
            assert!(
                e < 1e-4,
                "{name} conic {i}: {:?} vs {:?}",
                p.conic,
                &conics[3 * i..3 * i + 3]
            );
            if antialiased {
                let comp = fx.get("compensations")[i];
                let o = fx.get("opacities")[i];
                assert!(
                    (p.opacity - o * comp).abs() < 1e-5,
                    "{name} compensation {i}"
                );
            }
        }
        assert_eq!(visible as f64, fx.meta("n_visible_cuda"), "{name}");
    }
}

#[test]
fn sh_colours_match_gsplat() {
    for degree in 0..=3 {
        let fx = Fixture::load(&format!("sh_{degree}"));
        let dirs = fx.get("dirs");
        let coeffs = fx.get("coeffs");
        let (want, rendered) = (fx.get("colors"), fx.get("colors_rendered"));
        let k = (degree + 1) * (degree + 1);
        for i in 0..dirs.len() / 3 {
            let c: Vec<f32> = coeffs[i * k * 3..(i + 1) * k * 3]
                .iter()
                .map(|&v| v as f32)
                .collect();
            let d = DVec3::new(dirs[3 * i], dirs[3 * i + 1], dirs[3 * i + 2]);
            let rgb = eval_sh(degree, &c, d);
            assert!(
                rel_max(&rgb, &want[3 * i..3 * i + 3], 1.0) < 1e-5,
                "degree {degree} splat {i}"
            );
            let clamped = rgb.map(|v| (v + 0.5).max(0.0));
            assert!(rel_max(&clamped, &rendered[3 * i..3 * i + 3], 1.0) < 1e-5);
        }
    }
}

#[test]
fn tile_ranges_match_gsplat() {
    let fx = Fixture::load("isect_pinhole");
    let (means2d, radii) = (fx.get("means2d"), fx.get("radii"));
    let tiles = [fx.meta("tile_width") as u32, fx.meta("tile_height") as u32];
    let per_gauss = fx.get("tiles_per_gauss");
    for i in 0..per_gauss.len() {
        let radius = [radii[2 * i] as i32, radii[2 * i + 1] as i32];
        let r = tile_range([means2d[2 * i], means2d[2 * i + 1]], radius, tiles);
        let count = if radius[0] > 0 && radius[1] > 0 {
            (r[1] - r[0]) * (r[3] - r[2])
        } else {
            0
        };
        assert_eq!(count as f64, per_gauss[i], "splat {i}");
    }
}

#[test]
fn compositing_matches_gsplats_rasterizer() {
    use splatting_tapir::splat::reference::{rasterize, Projected};
    let fx = Fixture::load("raster_small");
    let (means2d, conics, colors) = (fx.get("means2d"), fx.get("conics"), fx.get("colors"));
    let (opacities, radii, depths) = (fx.get("opacities"), fx.get("radii"), fx.get("depths"));
    let projected: Vec<Projected> = (0..opacities.len())
        .map(|i| Projected {
            radius: [radii[2 * i] as i32, radii[2 * i + 1] as i32],
            mean2d: [means2d[2 * i], means2d[2 * i + 1]],
            depth: depths[i],
            conic: [conics[3 * i], conics[3 * i + 1], conics[3 * i + 2]],
            opacity: opacities[i],
            color: [colors[3 * i], colors[3 * i + 1], colors[3 * i + 2]],
        })
        .collect();
    let bg = fx.get("backgrounds");
    let options = RenderOptions {
        background: [bg[0] as f32, bg[1] as f32, bg[2] as f32],
        max_alpha: fx.meta("alpha_max") as f32,
        ..RenderOptions::default()
    };
    let mut camera = Fixture::load("raster_small").camera();
    camera.size = splatting_tapir::geometry::ImageSize::new(32, 24);
    let img = rasterize(&projected, &camera, &options);
    let e = rel_max(&img.rgb, fx.get("render_colors"), 1.0);
    assert!(e < 1e-5, "colours differ by {e}");
    let e = rel_max(&img.alpha, fx.get("render_alphas"), 1.0);
    assert!(e < 1e-5, "alphas differ by {e}");
    // A negative control: INRIA's 0.99 cap changes the pixel that hits 0.999.
    let capped = rasterize(
        &projected,
        &camera,
        &RenderOptions {
            max_alpha: 0.99,
            ..options
        },
    );
    assert!(rel_max(&capped.rgb, fx.get("render_colors"), 1.0) > 1e-4);
}
