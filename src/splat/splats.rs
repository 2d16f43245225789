//! Splat parameters as they are trained and stored: means, log-scales,
//! unnormalised w-first quaternions, opacity logits and spherical-harmonic
//! colour coefficients (degree 0-3).

use glam::DVec3;

/// SH coefficients per colour channel at `degree`: `(degree + 1)^2`.
pub const fn sh_coeffs(degree: usize) -> usize {
    (degree + 1) * (degree + 1)
}

/// Highest SH degree.
pub const MAX_SH_DEGREE: usize = 3;

/// `C0` of the degree-0 SH basis: colour = 0.5 + C0 * DC.
pub const SH_C0: f64 = 0.282_094_791_773_878_14;

/// Splats on the CPU, pre-activation (as INRIA's PLY stores them).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostSplats {
    /// Centres, world coordinates.
    pub means: Vec<[f32; 3]>,
    /// Natural logs of the three axis scales.
    pub log_scales: Vec<[f32; 3]>,
    /// Rotations as quaternions (w, x, y, z), not necessarily normalised.
    pub quats: Vec<[f32; 4]>,
    /// Opacity logits: opacity = sigmoid(logit).
    pub opacity_logits: Vec<f32>,
    /// SH degree of `sh` (0..=3).
    pub sh_degree: usize,
    /// Colour coefficients, `len() x sh_coeffs(sh_degree) x 3`: per splat,
    /// coefficient-major, RGB innermost (gsplat's `[N, K, 3]`).
    pub sh: Vec<f32>,
}

impl HostSplats {
    /// Number of splats.
    pub fn len(&self) -> usize {
        self.means.len()
    }

    /// The median of the means per axis and the median distance of the
    /// means from it: where a viewer without cameras starts looking, robust
    /// to the few far-away splats every trained scene has. `(0, 0)` when empty.
    pub fn centre_and_spread(&self) -> (glam::DVec3, f64) {
        let median = |mut v: Vec<f64>| -> f64 {
            if v.is_empty() {
                return 0.0;
            }
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        let finite: Vec<glam::DVec3> = self
            .means
            .iter()
            .map(|m| glam::DVec3::new(m[0] as f64, m[1] as f64, m[2] as f64))
            .filter(|m| m.is_finite())
            .collect();
        let centre = glam::DVec3::new(
            median(finite.iter().map(|m| m.x).collect()),
            median(finite.iter().map(|m| m.y).collect()),
            median(finite.iter().map(|m| m.z).collect()),
        );
        let spread = median(finite.iter().map(|m| (*m - centre).length()).collect());
        (centre, spread)
    }

    /// No splats.
    pub fn is_empty(&self) -> bool {
        self.means.is_empty()
    }

    /// Coefficients per channel.
    pub fn coeffs(&self) -> usize {
        sh_coeffs(self.sh_degree)
    }

    /// Checks that every array has one entry per splat.
    pub fn check(&self) -> Result<(), String> {
        let n = self.len();
        if self.sh_degree > MAX_SH_DEGREE {
            return Err(format!("SH degree {} > {MAX_SH_DEGREE}", self.sh_degree));
        }
        for (name, len, want) in [
            ("log_scales", self.log_scales.len(), n),
            ("quats", self.quats.len(), n),
            ("opacity_logits", self.opacity_logits.len(), n),
            ("sh", self.sh.len(), n * self.coeffs() * 3),
        ] {
            if len != want {
                return Err(format!(
                    "{name} has {len} values, {want} expected for {n} splats"
                ));
            }
        }
        Ok(())
    }

    /// Splats at the points of a coloured cloud, as INRIA initialises them:
    /// scale the root mean square distance to the 3 nearest neighbours
    /// (isotropic), identity rotation, opacity 0.1, the colour as SH DC and
    /// higher coefficients 0.
    pub fn from_points(points: &[(DVec3, [f32; 3])], sh_degree: usize) -> Self {
        let positions: Vec<DVec3> = points.iter().map(|p| p.0).collect();
        let dist = mean_sq_distance_to_3_nearest(&positions);
        let k = sh_coeffs(sh_degree);
        let mut s = HostSplats {
            sh_degree,
            ..Default::default()
        };
        for (i, (p, rgb)) in points.iter().enumerate() {
            s.means.push([p.x as f32, p.y as f32, p.z as f32]);
            let log_scale = (0.5 * dist[i].max(1e-14).ln()) as f32;
            s.log_scales.push([log_scale; 3]);
            s.quats.push([1.0, 0.0, 0.0, 0.0]);
            s.opacity_logits.push(logit(0.1));
            s.sh.extend(rgb.iter().map(|&c| ((c as f64 - 0.5) / SH_C0) as f32));
            s.sh.extend(std::iter::repeat_n(0.0, (k - 1) * 3));
        }
        s
    }
}

/// The inverse of the sigmoid.
pub fn logit(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

/// Per point, the mean squared distance to its 3 nearest other points (the
/// available ones when there are fewer), on a uniform grid of cells so a
/// million points take seconds rather than hours.
pub fn mean_sq_distance_to_3_nearest(points: &[DVec3]) -> Vec<f64> {
    let n = points.len();
    if n < 2 {
        return vec![1e-4; n];
    }
    let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
    for p in points.iter().filter(|p| p.is_finite()) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    // About two points per cell.
    let extent = (hi - lo).max(DVec3::splat(1e-9));
    let cell = (extent.x * extent.y * extent.z * 2.0 / n as f64)
        .cbrt()
        .max(extent.max_element() / 1024.0);
    let key = |p: &DVec3| {
        let c = ((*p - lo) / cell).floor();
        (c.x as i64, c.y as i64, c.z as i64)
    };
    let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<usize>> = Default::default();
    for (i, p) in points.iter().enumerate() {
        if p.is_finite() {
            grid.entry(key(p)).or_default().push(i);
        }
    }
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if !p.is_finite() {
                return 1e-4;
            }
            let (cx, cy, cz) = key(p);
            let mut best = [f64::MAX; 3];
            // Grow the searched shell until 3 neighbours are found and no
            // closer one can lie outside it.
            for r in 1i64.. {
                best = [f64::MAX; 3];
                for x in cx - r..=cx + r {
                    for y in cy - r..=cy + r {
                        for z in cz - r..=cz + r {
                            for &j in grid.get(&(x, y, z)).into_iter().flatten() {
                                if j == i {
                                    continue;
                                }
                                let d = p.distance_squared(points[j]);
                                if d < best[2] {
                                    best[2] = d;
                                    best.sort_by(f64::total_cmp);
                                }
                            }
                        }
                    }
                }
                let reach = (r as f64 * cell).powi(2);
                if (best[2] <= reach) || (2 * r + 1) as f64 * cell > 2.0 * extent.max_element() {
                    break;
                }
            }
            let found: Vec<f64> = best.into_iter().filter(|d| *d < f64::MAX).collect();
            if found.is_empty() {
                1e-4
            } else {
                found.iter().sum::<f64>() / found.len() as f64
            }
        })
        .collect()
}
