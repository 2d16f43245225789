//! Drift correction for Lucas–Kanade tracks: every observation re-aligned
//! against its query frame's window with an affine warp and a gain and
//! bias, the remedy of the "template update problem" (Matthews, Ishikawa
//! & Baker 2004) and Shi & Tomasi's affine check of a feature against its
//! first appearance (1994).
//!
//! Why: pyramidal LK matches each frame against the one before, so its
//! sub-pixel errors add up along a track. Measured on the synthetic
//! orbit (60 frames of 640×480, 5° a frame): the median error against
//! the ground truth grows by 0.2 px a frame, 2 px after ten frames —
//! where bundle adjustment needs a fraction of a pixel. Aligning with the
//! query frame's window instead bounds the error by one alignment's,
//! whatever the track's age. A translation alone cannot match a window
//! seen 30° apart, so the warp is affine (the window of a plane seen
//! from elsewhere is an affine image of it to first order), and a gain
//! and bias absorb auto-exposure.
//!
//! The walk: from the query frame outwards in both directions, each frame
//! starts from the warp of the frame before it, moved by LK's own
//! frame-to-frame motion (which is good over one frame), and runs
//! inverse-compositional Gauss–Newton (Baker & Matthews 2004) on the
//! query window. An observation whose alignment does not converge, whose
//! normalised correlation with the query window is low, or that lands
//! farther from its start than one frame's error allows, is lost — and,
//! as in KLT, a point once lost stays lost: it is an occlusion edge, a
//! reflection or a window no affine map explains, whose LK track was
//! drifting. Its positions from there on go on as LK moved them (marked
//! not visible). Tried and dropped: anchoring such a track again on the
//! frame before (at a correlation of 0.7 or 0.95) kept 10 % more
//! observations and made every trajectory measured worse (synthetic orbit
//! ATE 0.006 % -> 0.010 %, RPE 0.018° -> 0.031°; the textureless room and
//! the phone video alike).
//!
//! What it gives (TAP-Vid's metrics on 60 frames of 640×480, 600
//! corners, against OpenCV's tracker alone): δ_avg up on every scene
//! (textured room 0.839 → 0.848, orbit 0.513 → 0.554, textureless room
//! 0.773 → 0.806), occlusion accuracy down (0.849 → 0.771 on the room: the
//! drifting points it ends are visible in the ground truth), average
//! Jaccard within ±0.015; and the poses, which need sub-pixel tracks, 2–20×
//! better (BENCHMARKS.md).
//!
//! CPU code: it runs after the GPU's tracking on each chunk, on the
//! frames already in memory, one thread per core.

use image::RgbImage;
use rayon::prelude::*;

/// The alignment's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnchorOptions {
    /// Window side in pixels (odd). LK's 21: on the synthetic orbit 25 and
    /// 31 lost more tracks and were less accurate (wider windows straddle
    /// depth edges, where no affine map fits), 15 and 17 were slightly
    /// more accurate but kept fewer long tracks.
    pub window: usize,
    /// Gauss–Newton iterations at most.
    pub iterations: u32,
    /// Converged when the window's centre moves less than this, pixels.
    pub epsilon: f32,
    /// Lost below this normalised cross-correlation with the query window.
    pub min_ncc: f32,
    /// Lost when the alignment moves the point farther than this from
    /// where LK's motion put it, pixels.
    pub max_step_px: f32,
}

impl Default for AnchorOptions {
    fn default() -> Self {
        Self {
            window: 21,
            iterations: 40,
            epsilon: 0.02,
            min_ncc: 0.7,
            max_step_px: 3.0,
        }
    }
}

/// What the correction did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AnchorReport {
    /// Observations aligned (the query frames' own not counted).
    pub aligned: usize,
    /// Observations lost by the checks (and those after them on the track).
    pub lost: usize,
    /// Median move from where LK's motion over one frame put the point, pixels.
    pub median_shift_px: f32,
}

/// A grey image as f32 (OpenCV's integer RGB→grey, as LK's kernel).
#[derive(Clone)]
pub struct Grey {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Grey {
    /// OpenCV's `COLOR_RGB2GRAY` with the 15-bit weights of LK's `grey`
    /// kernel (`shaders/track/klt.wgsl`), so both see the same intensities.
    pub fn of(image: &RgbImage) -> Self {
        let data = image
            .pixels()
            .map(|p| {
                let v = p[0] as u32 * 9798 + p[1] as u32 * 19235 + p[2] as u32 * 3735 + 16384;
                (v >> 15) as f32
            })
            .collect();
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            data,
        }
    }

    /// Bilinear sample at `(x, y)`, pixel centres at integers, the border
    /// replicated beyond the image (a window may overhang it, as LK's
    /// does); `None` for a position that is not finite.
    fn sample(&self, x: f32, y: f32) -> Option<f32> {
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let d = &self.data;
        let row = |yy: usize| {
            let (a, b) = (d[yy * self.width + x0], d[yy * self.width + x1]);
            a + ax * (b - a)
        };
        let (top, bottom) = (row(y0), row(y1));
        Some(top + ay * (bottom - top))
    }

    /// Whether `(x, y)` lies on the image (pixel centres at integers).
    fn contains(&self, x: f32, y: f32) -> bool {
        x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f32 && y <= (self.height - 1) as f32
    }
}

/// An affine warp of window offsets: `x' = a · x + c`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Warp {
    a: [[f32; 2]; 2],
    c: [f32; 2],
}

impl Warp {
    fn at(c: [f32; 2]) -> Self {
        Self {
            a: [[1.0, 0.0], [0.0, 1.0]],
            c,
        }
    }

    fn apply(&self, dx: f32, dy: f32) -> (f32, f32) {
        (
            self.a[0][0] * dx + self.a[0][1] * dy + self.c[0],
            self.a[1][0] * dx + self.a[1][1] * dy + self.c[1],
        )
    }

    /// `self ∘ delta⁻¹`, the inverse-compositional update.
    fn compose_inverse(&self, delta: &[f32; 6]) -> Option<Self> {
        // delta = (a11 − 1, a21, a12, a22 − 1, tx, ty), as the Jacobian's columns.
        let (m00, m10, m01, m11) = (1.0 + delta[0], delta[1], delta[2], 1.0 + delta[3]);
        let det = m00 * m11 - m01 * m10;
        if det.abs() < 1e-6 {
            return None;
        }
        let inv = [[m11 / det, -m01 / det], [-m10 / det, m00 / det]];
        let a = &self.a;
        let na = [
            [
                a[0][0] * inv[0][0] + a[0][1] * inv[1][0],
                a[0][0] * inv[0][1] + a[0][1] * inv[1][1],
            ],
            [
                a[1][0] * inv[0][0] + a[1][1] * inv[1][0],
                a[1][0] * inv[0][1] + a[1][1] * inv[1][1],
            ],
        ];
        let (tx, ty) = (delta[4], delta[5]);
        let c = [
            self.c[0] - (na[0][0] * tx + na[0][1] * ty),
            self.c[1] - (na[1][0] * tx + na[1][1] * ty),
        ];
        Some(Self { a: na, c })
    }
}

/// A query window, with what inverse-compositional alignment precomputes.
struct Template {
    /// Window offsets and intensities.
    samples: Vec<(f32, f32, f32)>,
    /// Per sample: the steepest-descent row, zero-mean intensities' gradient times ∂W/∂p.
    sd: Vec<[f32; 6]>,
    /// The Gauss–Newton matrix's inverse.
    h_inv: [[f64; 6]; 6],
    mean: f32,
    /// Σ (T − mean)².
    energy: f32,
}

impl Template {
    fn new(image: &Grey, centre: [f32; 2], half: i32) -> Option<Self> {
        if !image.contains(centre[0], centre[1]) {
            return None;
        }
        let mut samples = Vec::with_capacity(((2 * half + 1) * (2 * half + 1)) as usize);
        let mut sd = Vec::with_capacity(samples.capacity());
        for j in -half..=half {
            for i in -half..=half {
                let (dx, dy) = (i as f32, j as f32);
                let (x, y) = (centre[0] + dx, centre[1] + dy);
                let v = image.sample(x, y)?;
                let gx = 0.5 * (image.sample(x + 1.0, y)? - image.sample(x - 1.0, y)?);
                let gy = 0.5 * (image.sample(x, y + 1.0)? - image.sample(x, y - 1.0)?);
                samples.push((dx, dy, v));
                sd.push([gx * dx, gy * dx, gx * dy, gy * dy, gx, gy]);
            }
        }
        let mut h = [[0f64; 6]; 6];
        for row in &sd {
            for r in 0..6 {
                for c in 0..6 {
                    h[r][c] += row[r] as f64 * row[c] as f64;
                }
            }
        }
        let h_inv = invert6(h)?;
        let mean = samples.iter().map(|s| s.2).sum::<f32>() / samples.len() as f32;
        let energy = samples.iter().map(|s| (s.2 - mean).powi(2)).sum::<f32>();
        (energy > 0.0).then_some(Self {
            samples,
            sd,
            h_inv,
            mean,
            energy,
        })
    }

    /// Aligns the window with `image` from `start`; the warp and the
    /// correlation, or `None` where it leaves the image or does not converge.
    fn align(&self, image: &Grey, start: Warp, o: &AnchorOptions) -> Option<(Warp, f32)> {
        let mut w = start;
        let mut warped = vec![0f32; self.samples.len()];
        for _ in 0..o.iterations {
            for (v, &(dx, dy, _)) in warped.iter_mut().zip(&self.samples) {
                let (x, y) = w.apply(dx, dy);
                *v = image.sample(x, y)?;
            }
            // Gain and bias by least squares of the template on the window,
            // so the error is in the template's intensities.
            let n = warped.len() as f32;
            let mi = warped.iter().sum::<f32>() / n;
            let (mut cov, mut var) = (0f32, 0f32);
            for (v, s) in warped.iter().zip(&self.samples) {
                cov += (v - mi) * (s.2 - self.mean);
                var += (v - mi) * (v - mi);
            }
            if var <= 0.0 {
                return None;
            }
            let gain = cov / var;
            let mut b = [0f64; 6];
            for ((v, s), sd) in warped.iter().zip(&self.samples).zip(&self.sd) {
                let e = (gain * (v - mi) + self.mean - s.2) as f64;
                for k in 0..6 {
                    b[k] += sd[k] as f64 * e;
                }
            }
            let mut delta = [0f32; 6];
            for (r, d) in delta.iter_mut().enumerate() {
                *d = (0..6).map(|c| self.h_inv[r][c] * b[c]).sum::<f64>() as f32;
            }
            let next = w.compose_inverse(&delta)?;
            let moved = (next.c[0] - w.c[0]).hypot(next.c[1] - w.c[1]);
            w = next;
            if moved < o.epsilon {
                let ncc = cov / (var * self.energy).sqrt();
                return Some((w, ncc));
            }
        }
        None
    }
}

/// Aligns `reference`'s window around `at` with `target`, starting from
/// the affine warp `a`, `c` of window offsets onto `target`'s pixels
/// (pixel centres at integers): guided matching's alignment
/// (the loop linking of `sfm::link`), where the start comes from the poses rather
/// than from LK. The aligned centre and its normalised correlation, or
/// `None` where the window has too little texture, the alignment leaves
/// the image or does not converge.
pub fn align_window(
    reference: &Grey,
    at: [f32; 2],
    target: &Grey,
    a: [[f32; 2]; 2],
    c: [f32; 2],
    options: &AnchorOptions,
) -> Option<([f32; 2], [[f32; 2]; 2], f32)> {
    let template = Template::new(reference, at, (options.window / 2) as i32)?;
    let (w, ncc) = template.align(target, Warp { a, c }, options)?;
    target.contains(w.c[0], w.c[1]).then_some((w.c, w.a, ncc))
}

/// Gauss–Jordan inverse of a symmetric positive-definite 6×6 matrix;
/// `None` when it is (nearly) singular: a window with too little texture.
fn invert6(mut m: [[f64; 6]; 6]) -> Option<[[f64; 6]; 6]> {
    let scale = (0..6).map(|i| m[i][i]).fold(0.0, f64::max);
    let mut inv = [[0f64; 6]; 6];
    for (i, row) in inv.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for col in 0..6 {
        let pivot = (col..6).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[pivot][col].abs() <= 1e-9 * scale {
            return None;
        }
        m.swap(col, pivot);
        inv.swap(col, pivot);
        let p = m[col][col];
        for k in 0..6 {
            m[col][k] /= p;
            inv[col][k] /= p;
        }
        for r in 0..6 {
            if r != col {
                let f = m[r][col];
                for k in 0..6 {
                    m[r][k] -= f * m[col][k];
                    inv[r][k] -= f * inv[col][k];
                }
            }
        }
    }
    Some(inv)
}

/// Re-aligns one track (`pos`, `vis`: its `T` frames, pixel centres at
/// integers) against its query frame `q`; returns (aligned, lost, shifts).
fn refine_track(
    frames: &[Grey],
    q: usize,
    pos: &mut [[f32; 2]],
    vis: &mut [bool],
    o: &AnchorOptions,
    tally: &mut Tally,
) {
    let half = (o.window / 2) as i32;
    let t = frames.len();
    // LK's own positions: its frame-to-frame motion seeds each alignment.
    let raw = pos.to_vec();
    let Some(template) = Template::new(&frames[q], raw[q], half) else {
        return;
    };
    for dir in [1isize, -1] {
        let mut warp = Warp::at(raw[q]);
        let mut f = q as isize + dir;
        while (0..t as isize).contains(&f) {
            let (cur, prev) = (f as usize, (f - dir) as usize);
            if !vis[cur] {
                break;
            }
            let motion = [raw[cur][0] - raw[prev][0], raw[cur][1] - raw[prev][1]];
            let start = Warp {
                c: [warp.c[0] + motion[0], warp.c[1] + motion[1]],
                ..warp
            };
            let result = template.align(&frames[cur], start, o).filter(|(w, ncc)| {
                frames[cur].contains(w.c[0], w.c[1])
                    && *ncc >= o.min_ncc
                    && (w.c[0] - start.c[0]).hypot(w.c[1] - start.c[1]) <= o.max_step_px
            });
            let Some((w, _)) = result else {
                // Not visible from here outwards. The positions go on as LK
                // moved them, from the last aligned one, so a reader of
                // the tracks that ignores visibility still sees the point
                // where LK followed it.
                let offset = [pos[prev][0] - raw[prev][0], pos[prev][1] - raw[prev][1]];
                let mut g = f;
                while (0..t as isize).contains(&g) && vis[g as usize] {
                    let k = g as usize;
                    vis[k] = false;
                    pos[k] = [raw[k][0] + offset[0], raw[k][1] + offset[1]];
                    tally.lost += 1;
                    g += dir;
                }
                break;
            };
            tally
                .shifts
                .push((w.c[0] - start.c[0]).hypot(w.c[1] - start.c[1]));
            warp = w;
            pos[cur] = w.c;
            tally.aligned += 1;
            f += dir;
        }
    }
}

/// What one thread's tracks did.
#[derive(Default)]
struct Tally {
    aligned: usize,
    lost: usize,
    shifts: Vec<f32>,
}

/// Re-aligns every observation of `n` tracks over the `frames` of a clip
/// against its query frame (`pos`, `vis`: `[n, T]`, pixel centres at
/// integers; `query_frames[i]` is track `i`'s), on every core.
pub fn refine_to_anchors(
    frames: &[Grey],
    query_frames: &[usize],
    pos: &mut [[f32; 2]],
    vis: &mut [bool],
    options: &AnchorOptions,
) -> AnchorReport {
    let t = frames.len();
    let n = query_frames.len();
    if n == 0 || t == 0 {
        return AnchorReport::default();
    }
    // A track's positions and visibilities are `t` consecutive entries.
    let results: Vec<Tally> = pos
        .par_chunks_mut(t)
        .zip(vis.par_chunks_mut(t))
        .zip(query_frames.par_iter())
        .fold(Tally::default, |mut tally, ((pos, vis), &q)| {
            refine_track(frames, q, pos, vis, options, &mut tally);
            tally
        })
        .collect();
    let mut report = AnchorReport::default();
    let mut shifts = Vec::new();
    for r in results {
        report.aligned += r.aligned;
        report.lost += r.lost;
        shifts.extend(r.shifts);
    }
    if !shifts.is_empty() {
        let k = shifts.len() / 2;
        report.median_shift_px = *shifts.select_nth_unstable_by(k, f32::total_cmp).1;
    }
    report
}
