//! Image quality of renders against held-out photographs: PSNR and SSIM
//! (INRIA's: 11×11 Gaussian window, σ = 1.5, zero padding), in f64 on the
//! CPU; and the rendered depth's error where the view's depth is known.

use image::RgbImage;

use super::loss::gaussian_taps;

/// Values of an RGB image in 0..1, row-major `[H, W, 3]`.
pub fn to_unit(image: &RgbImage) -> Vec<f64> {
    image
        .pixels()
        .flat_map(|p| p.0)
        .map(|v| v as f64 / 255.0)
        .collect()
}

/// PSNR in dB of `x` against `y` (both in 0..1; `x` clamped as images are
/// saved); infinite for identical images.
pub fn psnr(x: &[f64], y: &[f64]) -> f64 {
    let mse = x
        .iter()
        .zip(y)
        .map(|(a, b)| (a.clamp(0.0, 1.0) - b).powi(2))
        .sum::<f64>()
        / x.len().max(1) as f64;
    -10.0 * mse.log10()
}

/// Mean absolute relative error `|D - D*| / D*` of a rendered depth map
/// against the known one, over the pixels where both are positive and
/// finite; `None` when there are none.
pub fn depth_abs_rel(rendered: &[f32], known: &[f32]) -> Option<f64> {
    let ok = |v: f32| v > 0.0 && v.is_finite();
    let (sum, n) = rendered
        .iter()
        .zip(known)
        .filter(|(d, t)| ok(**d) && ok(**t))
        .fold((0.0, 0usize), |(s, n), (&d, &t)| {
            (s + ((d - t) / t).abs() as f64, n + 1)
        });
    (n > 0).then(|| sum / n as f64)
}

/// Mean SSIM of `x` against `y` (`[H, W, 3]` in 0..1).
pub fn ssim(x: &[f64], y: &[f64], width: usize, height: usize) -> f64 {
    let taps = gaussian_taps();
    let r = taps.len() / 2;
    let blur = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        // Separable: rows then columns, zero outside the image.
        let n = width * height * 3;
        let mut h = vec![0.0; n];
        for py in 0..height {
            for px in 0..width {
                for c in 0..3 {
                    let mut s = 0.0;
                    for (k, t) in taps.iter().enumerate() {
                        let qx = px as isize + k as isize - r as isize;
                        if qx >= 0 && (qx as usize) < width {
                            s += t * f((py * width + qx as usize) * 3 + c);
                        }
                    }
                    h[(py * width + px) * 3 + c] = s;
                }
            }
        }
        let mut v = vec![0.0; n];
        for py in 0..height {
            for px in 0..width {
                for c in 0..3 {
                    let mut s = 0.0;
                    for (k, t) in taps.iter().enumerate() {
                        let qy = py as isize + k as isize - r as isize;
                        if qy >= 0 && (qy as usize) < height {
                            s += t * h[(qy as usize * width + px) * 3 + c];
                        }
                    }
                    v[(py * width + px) * 3 + c] = s;
                }
            }
        }
        v
    };
    let xc: Vec<f64> = x.iter().map(|v| v.clamp(0.0, 1.0)).collect();
    let mx = blur(&|i| xc[i]);
    let my = blur(&|i| y[i]);
    let mxx = blur(&|i| xc[i] * xc[i]);
    let myy = blur(&|i| y[i] * y[i]);
    let mxy = blur(&|i| xc[i] * y[i]);
    let (c1, c2) = (1e-4, 9e-4);
    let n = mx.len();
    (0..n)
        .map(|i| {
            let (sxx, syy, sxy) = (
                mxx[i] - mx[i] * mx[i],
                myy[i] - my[i] * my[i],
                mxy[i] - mx[i] * my[i],
            );
            (2.0 * mx[i] * my[i] + c1) * (2.0 * sxy + c2)
                / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (sxx + syy + c2))
        })
        .sum::<f64>()
        / n.max(1) as f64
}
