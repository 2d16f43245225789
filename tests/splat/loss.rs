//! The photometric loss, the depth term and Adam: GPU against the f64
//! references, and the loss gradients against central finite differences.

use rand::{Rng, SeedableRng};
use splatting_tapir::gpu::Tensor;
use splatting_tapir::splat::adam::{Adam, AdamState, Rates};
use splatting_tapir::splat::loss::{DepthLoss, PhotometricLoss, SsimLayout, Target};

use super::rel_max;
use crate::common::ctx;

fn image_pair(w: usize, h: usize, seed: u64) -> (Vec<f64>, image::RgbImage) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let target = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let base = ((x * 7 + y * 3) % 256) as u8;
        image::Rgb([base, 255 - base, rng.random_range(0..=255)])
    });
    let x: Vec<f64> = target
        .pixels()
        .flat_map(|p| p.0)
        .map(|v| (v as f64 / 255.0 + rng.random_range(-0.2..0.2)).clamp(0.0, 1.0))
        .collect();
    (x, target)
}

fn target_f64(t: &image::RgbImage) -> Vec<f64> {
    t.pixels()
        .flat_map(|p| p.0)
        .map(|v| v as f64 / 255.0)
        .collect()
}

/// Both layouts against the f64 reference, on sizes that are not multiples
/// of a run (8): a run ends inside the image on both axes, and one image is
/// narrower than a run.
#[test]
fn loss_and_gradient_match_the_reference_in_both_layouts() {
    for (w, h, seed) in [(40, 30, 1), (29, 19, 3), (5, 13, 4)] {
        let (x, target) = image_pair(w, h, seed);
        let loss = PhotometricLoss::default();
        let (want, grad) = loss.reference(&x, &target_f64(&target), w, h);
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let rendered = Tensor::from_slice(ctx(), &xf, &[h, w, 3]).unwrap();
        let t = Target::upload(ctx(), &target).unwrap();
        let mut grads = Vec::new();
        for layout in [SsimLayout::PerPixel, SsimLayout::Runs] {
            let out = loss.forward_in(ctx(), &rendered, &t, layout).unwrap();
            let map = out.loss_map.to_vec(ctx()).unwrap();
            let got = map.iter().map(|&v| v as f64).sum::<f64>() / (w * h * 3) as f64;
            // Measured: at most 1.3e-7 relative (f32 sums of 121 taps).
            assert!(
                (got - want).abs() < 1e-6 * want,
                "{layout:?} {w}x{h}: loss {got} vs {want}"
            );
            let v = out.v_image.to_vec(ctx()).unwrap();
            let g: Vec<f64> = (0..w * h * 3)
                .map(|i| v[5 * (i / 3) + i % 3] as f64)
                .collect();
            let e = rel_max(&g, &grad, 1e-12);
            // Measured: at most 6.3e-6 of the largest component.
            assert!(e < 2e-5, "{layout:?} {w}x{h}: gradient differs by {e}");
            assert!(
                v.chunks(5).all(|p| p[3] == 0.0 && p[4] == 0.0),
                "depth and alpha slots stay 0"
            );
            grads.push(g);
        }
        // The layouts differ only in the rounding of w·(a·a) against (w·a)·a:
        // measured at most 3.3e-6.
        let e = rel_max(&grads[1], &grads[0], 1e-12);
        assert!(e < 1e-5, "{w}x{h}: the layouts differ by {e}");
    }
}

#[test]
fn loss_gradient_matches_finite_differences() {
    let (w, h) = (14, 12);
    let (x, target) = image_pair(w, h, 2);
    let y = target_f64(&target);
    let loss = PhotometricLoss::default();
    let (_, grad) = loss.reference(&x, &y, w, h);
    let eps = 1e-6;
    let mut fd = Vec::new();
    for i in 0..x.len() {
        let (mut a, mut b) = (x.clone(), x.clone());
        a[i] += eps;
        b[i] -= eps;
        fd.push((loss.reference(&a, &y, w, h).0 - loss.reference(&b, &y, w, h).0) / (2.0 * eps));
    }
    let diff = grad
        .iter()
        .zip(&fd)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm = fd.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(diff / norm < 1e-5, "relative L2 {}", diff / norm);
}

/// Rendered depths around 1-5 and their targets, with every case the term
/// must skip: unknown targets (0, negative, NaN, inf) and undrawn pixels.
fn depth_pair(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let d: Vec<f64> = (0..n)
        .map(|i| match i % 17 {
            3 => 0.0,
            _ => rng.random_range(0.5..5.0),
        })
        .collect();
    let t: Vec<f64> = d
        .iter()
        .enumerate()
        .map(|(i, &d)| match i % 13 {
            1 => 0.0,
            4 => -1.0,
            7 => f64::NAN,
            9 => f64::INFINITY,
            _ => d * rng.random_range(0.7..1.4),
        })
        .collect();
    (d, t)
}

#[test]
fn depth_term_matches_the_reference_and_adds_into_the_depth_slot() {
    let (w, h) = (23, 11);
    let (d, t) = depth_pair(w * h, 3);
    let term = DepthLoss { weight: 0.7 };
    let (want, grad) = term.reference(&d, &t);
    let up = |v: &[f64]| {
        let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        Tensor::from_slice(ctx(), &f, &[h, w]).unwrap()
    };
    // v_image already holds the photometric gradient: the term adds to it.
    let before: Vec<f32> = (0..w * h * 5).map(|i| (i % 7) as f32 * 0.01).collect();
    let v_image = Tensor::from_slice(ctx(), &before, &[h, w, 5]).unwrap();
    let map = term.forward(ctx(), &up(&d), &up(&t), &v_image).unwrap();
    let got = map
        .to_vec(ctx())
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .sum::<f64>()
        / (w * h) as f64;
    assert!(want > 0.0);
    assert!((got - want).abs() < 1e-5 * want, "term {got} vs {want}");
    let v = v_image.to_vec(ctx()).unwrap();
    let g: Vec<f64> = (0..w * h)
        .map(|i| (v[5 * i + 3] - before[5 * i + 3]) as f64)
        .collect();
    let e = rel_max(&g, &grad, 1e-12);
    assert!(e < 1e-4, "gradient differs by {e} of its largest value");
    let skipped = (0..w * h).filter(|&i| grad[i] == 0.0).count();
    assert!(skipped > (w * h) / 4, "the masked cases were not exercised");
    for i in 0..w * h {
        for c in [0, 1, 2, 4] {
            assert_eq!(
                v[5 * i + c],
                before[5 * i + c],
                "slot {c} of pixel {i} changed"
            );
        }
        if grad[i] == 0.0 {
            assert_eq!(v[5 * i + 3], before[5 * i + 3], "skipped pixel {i} changed");
        }
    }
}

#[test]
fn depth_term_gradient_matches_finite_differences() {
    let (d, t) = depth_pair(200, 4);
    let term = DepthLoss { weight: 1.3 };
    let (_, grad) = term.reference(&d, &t);
    let eps = 1e-7;
    let fd: Vec<f64> = (0..d.len())
        .map(|i| {
            let (mut a, mut b) = (d.clone(), d.clone());
            a[i] += eps;
            b[i] -= eps;
            (term.reference(&a, &t).0 - term.reference(&b, &t).0) / (2.0 * eps)
        })
        .collect();
    // Undrawn pixels (depth 0) are a kink of the mask: compare elsewhere.
    let (mut diff, mut norm) = (0.0, 0.0);
    for i in (0..d.len()).filter(|&i| d[i] > 0.0) {
        diff += (grad[i] - fd[i]).powi(2);
        norm += fd[i] * fd[i];
    }
    assert!(norm > 0.0);
    assert!(
        (diff / norm).sqrt() < 1e-5,
        "relative L2 {}",
        (diff / norm).sqrt()
    );
}

#[test]
fn adam_matches_the_reference_across_chunks() {
    // 5 chunks of 192 and one of 47: fours in vec4, the last 3 one by one.
    let n = 1007;
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut p: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let (mut m, mut v) = (vec![0.0; n], vec![0.0; n]);
    let pt = Tensor::from_slice(
        ctx(),
        &p.iter().map(|&x| x as f32).collect::<Vec<_>>(),
        &[n],
    )
    .unwrap();
    let state = AdamState::zeros(ctx(), &[n]).unwrap();
    let adam = Adam::default();
    for t in 1..=3 {
        let g: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let gt = Tensor::from_slice(
            ctx(),
            &g.iter().map(|&x| x as f32).collect::<Vec<_>>(),
            &[n],
        )
        .unwrap();
        // Chunks of 192 values: several dispatches with aligned offsets.
        // Rows of 12 values whose first 3 take their own rate (the SH layout).
        let rates = Rates {
            lr: 0.01,
            row: 12,
            head: 3,
            head_lr: 0.05,
        };
        adam.step(ctx(), &pt, &gt, &state, rates, t, n, 192)
            .unwrap();
        adam.reference(&mut p, &g, &mut m, &mut v, rates, t);
    }
    let got: Vec<f64> = pt
        .to_vec(ctx())
        .unwrap()
        .iter()
        .map(|&x| x as f64)
        .collect();
    assert!(rel_max(&got, &p, 1.0) < 1e-6);
}
