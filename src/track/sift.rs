//! SIFT keypoints and descriptors (Lowe 2004), by the steps of OpenCV's
//! `SIFT_create()` with its defaults (not bit for bit): the image doubled, 3 layers an octave,
//! σ 1.6 over an assumed blur of 0.5, extrema of the difference of
//! Gaussians refined to sub-pixel and sub-scale, low contrast (0.04) and
//! edge-like (ratio 10) responses dropped, one keypoint per dominant
//! gradient orientation (36 bins, peaks within 80 % of the highest), and
//! the 4×4×8 histogram descriptor with trilinear weights, clamped at 0.2.
//!
//! Why descriptors at all, beside the tracker: photos of a scene taken
//! from around it, or frames sampled from a video with gaps, move too far
//! between shots for Lucas–Kanade to follow; COLMAP (the paper's classical
//! baseline) matches SIFT between every pair instead. This is the CPU
//! reference; matching and verification are `sfm::matches`.

use image::RgbImage;

/// SIFT's settings (OpenCV's defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SiftOptions {
    /// Layers per octave.
    pub octave_layers: usize,
    /// Extrema with a refined |DoG| below this / `octave_layers` are dropped.
    pub contrast_threshold: f32,
    /// Extrema whose principal-curvature ratio exceeds this are dropped.
    pub edge_threshold: f32,
    /// Blur of the first layer.
    pub sigma: f32,
    /// Double the image first (finer keypoints; OpenCV's default).
    pub upsample: bool,
    /// Keep at most this many keypoints, the strongest responses first.
    pub max_features: usize,
}

impl Default for SiftOptions {
    fn default() -> Self {
        Self {
            octave_layers: 3,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            sigma: 1.6,
            upsample: true,
            max_features: 8000,
        }
    }
}

/// A keypoint: position in input pixels (pixel centres at integers, as
/// OpenCV's), scale (σ in input pixels), orientation (radians) and |DoG|.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column.
    pub x: f32,
    /// Row.
    pub y: f32,
    /// σ of the keypoint's scale, input pixels.
    pub sigma: f32,
    /// Dominant gradient orientation, radians in [0, 2π).
    pub angle: f32,
    /// Refined |DoG| response.
    pub response: f32,
}

/// 128 values, unit length.
pub type Descriptor = [f32; 128];

/// A single-channel f32 image, row-major.
#[derive(Clone)]
struct Plane {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Plane {
    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }
}

/// OpenCV's grey (ITU-R 601 weights), in [0, 1].
fn grey(image: &RgbImage) -> Plane {
    let v = image
        .pixels()
        .map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0)
        .collect();
    Plane {
        w: image.width() as usize,
        h: image.height() as usize,
        v,
    }
}

/// Separable Gaussian blur with σ, the border reflected (OpenCV's
/// BORDER_REFLECT_101), the kernel 2·ceil(4σ)+1 wide.
fn blur(p: &Plane, sigma: f32) -> Plane {
    let r = (4.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= s);
    let reflect = |i: isize, n: usize| -> usize {
        let n = n as isize;
        let mut i = i;
        if n == 1 {
            return 0;
        }
        while i < 0 || i >= n {
            i = if i < 0 { -i } else { 2 * n - 2 - i };
        }
        i as usize
    };
    let (w, h) = (p.w, p.h);
    let ru = r as usize;
    let mut tmp = vec![0f32; w * h];
    let mut padded = vec![0f32; w + 2 * ru];
    for y in 0..h {
        let row = &p.v[y * w..(y + 1) * w];
        for (i, v) in padded.iter_mut().enumerate() {
            *v = row[reflect(i as isize - r, w)];
        }
        for (x, t) in tmp[y * w..(y + 1) * w].iter_mut().enumerate() {
            *t = k
                .iter()
                .zip(&padded[x..x + k.len()])
                .map(|(a, b)| a * b)
                .sum();
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for (j, kv) in k.iter().enumerate() {
            let src = reflect(y as isize + j as isize - r, h) * w;
            let (dst, row) = (&mut out[y * w..(y + 1) * w], &tmp[src..src + w]);
            for (d, s) in dst.iter_mut().zip(row) {
                *d += kv * s;
            }
        }
    }
    Plane { w, h, v: out }
}

/// Bilinear upsampling by 2 (OpenCV's INTER_LINEAR with its half-pixel
/// centres).
fn upsample(p: &Plane) -> Plane {
    let (w, h) = (p.w * 2, p.h * 2);
    let mut v = vec![0f32; w * h];
    for y in 0..h {
        let sy = ((y as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (p.h - 1) as f32);
        let (y0, fy) = (sy.floor() as usize, sy - sy.floor());
        let y1 = (y0 + 1).min(p.h - 1);
        for x in 0..w {
            let sx = ((x as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (p.w - 1) as f32);
            let (x0, fx) = (sx.floor() as usize, sx - sx.floor());
            let x1 = (x0 + 1).min(p.w - 1);
            let top = p.at(x0, y0) * (1.0 - fx) + p.at(x1, y0) * fx;
            let bottom = p.at(x0, y1) * (1.0 - fx) + p.at(x1, y1) * fx;
            v[y * w + x] = top * (1.0 - fy) + bottom * fy;
        }
    }
    Plane { w, h, v }
}

/// Every second pixel (OpenCV's octave step: the layer at 2σ, decimated).
fn halve(p: &Plane) -> Plane {
    let (w, h) = (p.w / 2, p.h / 2);
    let mut v = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            v.push(p.at(2 * x, 2 * y));
        }
    }
    Plane { w, h, v }
}

/// The Gaussian pyramid: `octaves` × (`layers` + 3) images.
fn gaussian_pyramid(base: Plane, octaves: usize, o: &SiftOptions) -> Vec<Vec<Plane>> {
    let s = o.octave_layers;
    let k = 2f32.powf(1.0 / s as f32);
    // The blur each layer adds to the one before it.
    let mut step = vec![o.sigma];
    for i in 1..s + 3 {
        let prev = o.sigma * k.powi(i as i32 - 1);
        let total = prev * k;
        step.push((total * total - prev * prev).sqrt());
    }
    let mut pyr: Vec<Vec<Plane>> = Vec::with_capacity(octaves);
    for oct in 0..octaves {
        let mut layers = Vec::with_capacity(s + 3);
        let first = if oct == 0 {
            base.clone()
        } else {
            halve(&pyr[oct - 1][s])
        };
        layers.push(first);
        for &sg in step.iter().skip(1) {
            let next = blur(layers.last().expect("a layer"), sg);
            layers.push(next);
        }
        pyr.push(layers);
    }
    pyr
}

/// Keypoints and descriptors of `image`, the strongest
/// [`SiftOptions::max_features`] (ties kept in scan order).
pub fn sift(image: &RgbImage, o: &SiftOptions) -> (Vec<Keypoint>, Vec<Descriptor>) {
    let mut g = grey(image);
    // The camera's own blur is taken as 0.5 (1.0 once doubled).
    let assumed = if o.upsample {
        g = upsample(&g);
        1.0
    } else {
        0.5
    };
    let first = (o.sigma * o.sigma - assumed * assumed).max(0.01).sqrt();
    let base = blur(&g, first);
    let octaves = ((base.w.min(base.h) as f32).log2() - 2.0).max(1.0) as usize;
    let pyr = gaussian_pyramid(base, octaves, o);
    let scale = if o.upsample { 0.5 } else { 1.0 };
    let mut found: Vec<(Keypoint, Descriptor)> = Vec::new();
    for (oct, layers) in pyr.iter().enumerate() {
        let dog: Vec<Plane> = layers
            .windows(2)
            .map(|w| Plane {
                w: w[0].w,
                h: w[0].h,
                v: w[1].v.iter().zip(&w[0].v).map(|(a, b)| a - b).collect(),
            })
            .collect();
        for e in extrema(&dog, o) {
            let layer = &layers[e.layer.round() as usize];
            let sigma_oct = o.sigma * 2f32.powf(e.layer / o.octave_layers as f32);
            let to_input = scale * 2f32.powi(oct as i32);
            for angle in orientations(layer, e.x, e.y, sigma_oct) {
                let d = descriptor(layer, e.x, e.y, sigma_oct, angle);
                found.push((
                    Keypoint {
                        x: e.x * to_input,
                        y: e.y * to_input,
                        sigma: sigma_oct * to_input,
                        angle,
                        response: e.response,
                    },
                    d,
                ));
            }
        }
    }
    found.sort_by(|a, b| b.0.response.total_cmp(&a.0.response));
    found.truncate(o.max_features);
    found.into_iter().unzip()
}

/// A refined extremum in octave coordinates.
struct Extremum {
    x: f32,
    y: f32,
    layer: f32,
    response: f32,
}

/// Scale-space extrema of one octave's DoG layers, refined (up to 5
/// Newton steps on the 3D quadratic) and checked for contrast and edges.
fn extrema(dog: &[Plane], o: &SiftOptions) -> Vec<Extremum> {
    let s = o.octave_layers;
    let prelim = 0.5 * o.contrast_threshold / s as f32;
    let (w, h) = (dog[0].w, dog[0].h);
    let border = 5usize;
    let mut out = Vec::new();
    if w <= 2 * border || h <= 2 * border {
        return out;
    }
    for l in 1..=s {
        for y in border..h - border {
            for x in border..w - border {
                let v = dog[l].at(x, y);
                if v.abs() <= prelim {
                    continue;
                }
                let mut is_max = true;
                let mut is_min = true;
                'n: for dl in 0..3 {
                    for dy in 0..3 {
                        for dx in 0..3 {
                            if dl == 1 && dy == 1 && dx == 1 {
                                continue;
                            }
                            let n = dog[l + dl - 1].at(x + dx - 1, y + dy - 1);
                            is_max &= v >= n;
                            is_min &= v <= n;
                            if !is_max && !is_min {
                                break 'n;
                            }
                        }
                    }
                }
                if is_max && v > 0.0 || is_min && v < 0.0 {
                    if let Some(e) = refine(dog, x, y, l, o) {
                        out.push(e);
                    }
                }
            }
        }
    }
    out
}

/// OpenCV's `adjustLocalExtrema`: the extremum of the quadratic fit, moved
/// to the nearest sample and fitted again while the offset exceeds half a
/// sample; then the contrast and edge tests.
fn refine(
    dog: &[Plane],
    mut x: usize,
    mut y: usize,
    mut l: usize,
    o: &SiftOptions,
) -> Option<Extremum> {
    let s = o.octave_layers;
    let (w, h) = (dog[0].w, dog[0].h);
    let border = 5usize;
    for _ in 0..5 {
        let d = |dl: isize, dy: isize, dx: isize| {
            dog[(l as isize + dl) as usize]
                .at((x as isize + dx) as usize, (y as isize + dy) as usize)
        };
        let g = [
            0.5 * (d(0, 0, 1) - d(0, 0, -1)),
            0.5 * (d(0, 1, 0) - d(0, -1, 0)),
            0.5 * (d(1, 0, 0) - d(-1, 0, 0)),
        ];
        let c = d(0, 0, 0);
        let dxx = d(0, 0, 1) + d(0, 0, -1) - 2.0 * c;
        let dyy = d(0, 1, 0) + d(0, -1, 0) - 2.0 * c;
        let dss = d(1, 0, 0) + d(-1, 0, 0) - 2.0 * c;
        let dxy = 0.25 * (d(0, 1, 1) - d(0, 1, -1) - d(0, -1, 1) + d(0, -1, -1));
        let dxs = 0.25 * (d(1, 0, 1) - d(1, 0, -1) - d(-1, 0, 1) + d(-1, 0, -1));
        let dys = 0.25 * (d(1, 1, 0) - d(1, -1, 0) - d(-1, 1, 0) + d(-1, -1, 0));
        let hm = [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]];
        let off = solve3(hm, g)?.map(|v| -v);
        if off.iter().all(|v| v.abs() < 0.5) {
            let contrast = c + 0.5 * (g[0] * off[0] + g[1] * off[1] + g[2] * off[2]);
            if contrast.abs() * (s as f32) < o.contrast_threshold {
                return None;
            }
            let (tr, det) = (dxx + dyy, dxx * dyy - dxy * dxy);
            let r = o.edge_threshold;
            if det <= 0.0 || tr * tr * r >= (r + 1.0) * (r + 1.0) * det {
                return None;
            }
            return Some(Extremum {
                x: x as f32 + off[0],
                y: y as f32 + off[1],
                layer: l as f32 + off[2],
                response: contrast.abs(),
            });
        }
        if off.iter().any(|v| v.abs() > 1e6) {
            return None;
        }
        x = (x as isize + off[0].round() as isize) as usize;
        y = (y as isize + off[1].round() as isize) as usize;
        l = (l as isize + off[2].round() as isize) as usize;
        if l < 1 || l > s || x < border || x >= w - border || y < border || y >= h - border {
            return None;
        }
    }
    None
}

/// Solves the 3×3 system `m v = b` (Cramer's rule); `None` when singular.
fn solve3(m: [[f32; 3]; 3], b: [f32; 3]) -> Option<[f32; 3]> {
    let det3 = |m: [[f32; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(m);
    if d.abs() < 1e-12 {
        return None;
    }
    let mut out = [0f32; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut mc = m;
        for r in 0..3 {
            mc[r][c] = b[r];
        }
        *o = det3(mc) / d;
    }
    Some(out)
}

/// The gradient (magnitude, angle) at an inner pixel.
fn gradient(p: &Plane, x: usize, y: usize) -> (f32, f32) {
    let dx = p.at(x + 1, y) - p.at(x - 1, y);
    let dy = p.at(x, y - 1) - p.at(x, y + 1);
    ((dx * dx + dy * dy).sqrt(), dy.atan2(dx))
}

/// OpenCV's `calcOrientationHist`: 36 bins over a radius of 3·1.5σ,
/// Gaussian-weighted by 1.5σ, smoothed by [1 4 6 4 1]/16; every peak
/// within 80 % of the highest, interpolated by a parabola. Angles are
/// measured with y up (OpenCV's convention, 360° − its own angle).
fn orientations(p: &Plane, x: f32, y: f32, sigma: f32) -> Vec<f32> {
    const BINS: usize = 36;
    let (cx, cy) = (x.round() as isize, y.round() as isize);
    let sg = 1.5 * sigma;
    let radius = (3.0 * sg).round() as isize;
    let mut hist = [0f32; BINS];
    for dy in -radius..=radius {
        for dx in -radius..=radius {
            let (px, py) = (cx + dx, cy + dy);
            if px <= 0 || py <= 0 || px >= p.w as isize - 1 || py >= p.h as isize - 1 {
                continue;
            }
            let (mag, ang) = gradient(p, px as usize, py as usize);
            let wgt = (-((dx * dx + dy * dy) as f32) / (2.0 * sg * sg)).exp();
            let deg = ang.to_degrees().rem_euclid(360.0);
            let bin = ((BINS as f32 * deg / 360.0).round() as usize) % BINS;
            hist[bin] += wgt * mag;
        }
    }
    let mut smooth = [0f32; BINS];
    for (i, s) in smooth.iter_mut().enumerate() {
        let h = |k: isize| hist[(i as isize + k).rem_euclid(BINS as isize) as usize];
        *s = (h(-2) + h(2)) / 16.0 + 4.0 * (h(-1) + h(1)) / 16.0 + 6.0 * h(0) / 16.0;
    }
    let max = smooth.iter().copied().fold(0.0, f32::max);
    let mut out = Vec::new();
    for i in 0..BINS {
        let (l, r) = (smooth[(i + BINS - 1) % BINS], smooth[(i + 1) % BINS]);
        let c = smooth[i];
        if c > l && c > r && c >= 0.8 * max {
            let bin = i as f32 + 0.5 * (l - r) / (l - 2.0 * c + r);
            let bin = bin.rem_euclid(BINS as f32);
            out.push((bin * std::f32::consts::TAU / BINS as f32).rem_euclid(std::f32::consts::TAU));
        }
    }
    out
}

/// OpenCV's `calcSIFTDescriptor`: a 4×4 grid of 8-bin orientation
/// histograms over a window of 3σ a cell, turned to the keypoint's angle,
/// each sample spread over its 8 neighbouring bins (trilinear) with a
/// Gaussian weight of half the window; normalised, clamped at 0.2 and
/// normalised again.
fn descriptor(p: &Plane, x: f32, y: f32, sigma: f32, angle: f32) -> Descriptor {
    const D: usize = 4;
    const N: usize = 8;
    let cell = 3.0 * sigma;
    let (cos, sin) = (angle.cos() / cell, angle.sin() / cell);
    let radius = ((cell * std::f32::consts::SQRT_2 * (D as f32 + 1.0) * 0.5).round() as isize)
        .min(((p.w * p.w + p.h * p.h) as f32).sqrt() as isize);
    let (cx, cy) = (x.round() as isize, y.round() as isize);
    let mut hist = [0f32; (D + 2) * (D + 2) * (N + 2)];
    let idx = |r: usize, c: usize, o: usize| (r * (D + 2) + c) * (N + 2) + o;
    let bins_per_rad = N as f32 / std::f32::consts::TAU;
    let exp_scale = -1.0 / (D as f32 * D as f32 * 0.5);
    for i in -radius..=radius {
        for j in -radius..=radius {
            // Rotated into the keypoint's frame, in cells.
            let c_rot = j as f32 * cos - i as f32 * sin;
            let r_rot = j as f32 * sin + i as f32 * cos;
            let rbin = r_rot + D as f32 / 2.0 - 0.5;
            let cbin = c_rot + D as f32 / 2.0 - 0.5;
            let (px, py) = (cx + j, cy + i);
            if rbin <= -1.0
                || rbin >= D as f32
                || cbin <= -1.0
                || cbin >= D as f32
                || px <= 0
                || py <= 0
                || px >= p.w as isize - 1
                || py >= p.h as isize - 1
            {
                continue;
            }
            let (mag, ang) = gradient(p, px as usize, py as usize);
            let wgt = ((c_rot * c_rot + r_rot * r_rot) * exp_scale).exp();
            let obin = (ang - angle).rem_euclid(std::f32::consts::TAU) * bins_per_rad;
            let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
            let (fr, fc, fo) = (rbin - r0, cbin - c0, obin - o0);
            let (r0, c0) = ((r0 + 1.0) as usize, (c0 + 1.0) as usize);
            let o0 = (o0 as usize) % N;
            let v = mag * wgt;
            for (dr, wr) in [(0, 1.0 - fr), (1, fr)] {
                for (dc, wc) in [(0, 1.0 - fc), (1, fc)] {
                    for (dox, wo) in [(0, 1.0 - fo), (1, fo)] {
                        hist[idx(r0 + dr, c0 + dc, (o0 + dox) % N)] += v * wr * wc * wo;
                    }
                }
            }
        }
    }
    let mut d = [0f32; 128];
    for r in 0..D {
        for c in 0..D {
            for o in 0..N {
                d[(r * D + c) * N + o] = hist[idx(r + 1, c + 1, o)];
            }
        }
    }
    let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
    let clamp = 0.2 * norm;
    d.iter_mut().for_each(|v| *v = v.min(clamp));
    let norm = d
        .iter()
        .map(|v| v * v)
        .sum::<f32>()
        .sqrt()
        .max(f32::EPSILON);
    d.iter_mut().for_each(|v| *v /= norm);
    d
}
