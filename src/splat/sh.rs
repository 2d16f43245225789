//! Spherical-harmonic colour up to degree 3, with INRIA's basis signs
//! (`-C1 y, +C1 z, -C1 x` at degree 1). `shaders/splat/common/sh.wgsl` is the
//! same function on the GPU.

use glam::DVec3;

use super::splats::SH_C0;

const C1: f64 = 0.488_602_511_902_919_9;
const C2: [f64; 5] = [
    1.092_548_430_592_079_2,
    -1.092_548_430_592_079_2,
    0.315_391_565_252_520_05,
    -1.092_548_430_592_079_2,
    0.546_274_215_296_039_6,
];
const C3: [f64; 7] = [
    -0.590_043_589_926_643_5,
    2.890_611_442_640_554,
    -0.457_045_799_464_465_8,
    0.373_176_332_590_115_4,
    -0.457_045_799_464_465_8,
    1.445_305_721_320_277,
    -0.590_043_589_926_643_5,
];

/// The SH basis up to `degree` at the direction `dir` (normalised here):
/// `(degree + 1)^2` values.
pub fn basis(degree: usize, dir: DVec3) -> Vec<f64> {
    let d = dir / dir.length();
    let (x, y, z) = (d.x, d.y, d.z);
    let mut b = vec![SH_C0];
    if degree >= 1 {
        b.extend([-C1 * y, C1 * z, -C1 * x]);
    }
    if degree >= 2 {
        let (xx, yy, zz, xy, yz, xz) = (x * x, y * y, z * z, x * y, y * z, x * z);
        b.extend([
            C2[0] * xy,
            C2[1] * yz,
            C2[2] * (2.0 * zz - xx - yy),
            C2[3] * xz,
            C2[4] * (xx - yy),
        ]);
        if degree >= 3 {
            b.extend([
                C3[0] * y * (3.0 * xx - yy),
                C3[1] * xy * z,
                C3[2] * y * (4.0 * zz - xx - yy),
                C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
                C3[4] * x * (4.0 * zz - xx - yy),
                C3[5] * z * (xx - yy),
                C3[6] * x * (xx - 3.0 * yy),
            ]);
        }
    }
    b
}

/// RGB from coefficients laid out `[k][channel]` (the first `(degree+1)^2`
/// of them are used), without the +0.5 offset.
pub fn eval_sh(degree: usize, coeffs: &[f32], dir: DVec3) -> [f64; 3] {
    let b = basis(degree, dir);
    let mut rgb = [0.0; 3];
    for (k, bk) in b.iter().enumerate() {
        for (c, v) in rgb.iter_mut().enumerate() {
            *v += bk * coeffs[3 * k + c] as f64;
        }
    }
    rgb
}
