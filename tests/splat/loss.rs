//! The photometric loss and Adam: GPU against the f64 references, and the
//! loss gradient against central finite differences.

use rand::{Rng, SeedableRng};
use splatting_tapir::gpu::Tensor;
use splatting_tapir::splat::adam::{Adam, AdamState, Rates};
use splatting_tapir::splat::loss::{PhotometricLoss, Target};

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

#[test]
fn loss_and_gradient_match_the_reference() {
    let (w, h) = (40, 30);
    let (x, target) = image_pair(w, h, 1);
    let loss = PhotometricLoss::default();
    let (want, grad) = loss.reference(&x, &target_f64(&target), w, h);
    let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let rendered = Tensor::from_slice(ctx(), &xf, &[h, w, 3]).unwrap();
    let t = Target::upload(ctx(), &target).unwrap();
    let out = loss.forward(ctx(), &rendered, &t).unwrap();
    let got: f64 = out
        .loss_map
        .to_vec(ctx())
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .sum::<f64>()
        / (w * h * 3) as f64;
    assert!((got - want).abs() < 1e-5 * want, "loss {got} vs {want}");
    let v = out.v_image.to_vec(ctx()).unwrap();
    let g: Vec<f64> = (0..w * h * 3)
        .map(|i| v[5 * (i / 3) + i % 3] as f64)
        .collect();
    let e = rel_max(&g, &grad, 1e-12);
    assert!(e < 1e-4, "gradient differs by {e} of its largest value");
    assert!(
        v.chunks(5).all(|p| p[3] == 0.0 && p[4] == 0.0),
        "depth and alpha slots stay 0"
    );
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

#[test]
fn adam_matches_the_reference_across_chunks() {
    let n = 1008;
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
