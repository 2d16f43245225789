//! The splat renderer on the CPU in f64: the oracle the GPU kernels are
//! checked against, and (with the cut-offs turned off in [`RenderOptions`])
//! a smooth function whose finite differences check the backward pass.
//! Each step follows gsplat 1.5.3's kernels: projection and culling
//! (`fully_fused_projection`), SH colour, tile ranges, front-to-back
//! compositing.

use glam::{DMat3, DQuat, DVec3};

use super::camera::SplatCamera;
use super::sh::eval_sh;
use super::splats::{sh_coeffs, HostSplats};
use super::{RenderOptions, TILE};

/// One splat after projection.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Projected {
    /// Half extents of the screen-space box in pixels (0, 0 when culled).
    pub radius: [i32; 2],
    /// Centre in pixels (corner convention).
    pub mean2d: [f64; 2],
    /// Camera-space depth.
    pub depth: f64,
    /// Inverse 2D covariance (a, b, c): sigma = ½(a dx² + c dy²) + b dx dy.
    pub conic: [f64; 3],
    /// Opacity after the sigmoid (and the antialiasing compensation).
    pub opacity: f64,
    /// RGB: SH + 0.5, clamped at 0.
    pub color: [f64; 3],
}

impl Projected {
    /// Whether the splat survived culling.
    pub fn visible(&self) -> bool {
        self.radius[0] > 0 && self.radius[1] > 0
    }

    /// Tile range `[x0, x1) x [y0, y1)` on a grid of `tiles` (columns, rows).
    pub fn tile_range(&self, tiles: [u32; 2]) -> [u32; 4] {
        tile_range(self.mean2d, self.radius, tiles)
    }

    /// Whether the splat's `alpha >= threshold` ellipse reaches a pixel
    /// centre of tile `(tx, ty)`: the binning test of
    /// `shaders/splat/common/tile_cover.wgsl`, which keeps of a splat's box
    /// only the tiles where some pixel takes it (every tile with no threshold).
    pub fn reaches(&self, tile: [u32; 2], alpha_threshold: f32) -> bool {
        if alpha_threshold.is_nan() || alpha_threshold <= 0.0 {
            return true;
        }
        let extent = 3.33f64.min((2.0 * (self.opacity / alpha_threshold as f64).ln()).sqrt());
        // The shader's margin for f32 rounding.
        let limit = extent * extent * 1.0001 + 1e-3;
        let t = TILE as f64;
        let lo = [0, 1].map(|k| self.mean2d[k] - (tile[k] as f64 * t + t - 0.5));
        let hi = [0, 1].map(|k| self.mean2d[k] - (tile[k] as f64 * t + 0.5));
        if lo[0] <= 0.0 && lo[1] <= 0.0 && hi[0] >= 0.0 && hi[1] >= 0.0 {
            return true;
        }
        let [a, b, c] = self.conic;
        // The quadratic along an edge of the box of offsets, at its vertex
        // clamped to the edge: the convex quadratic's minimum lies on one.
        let edge = |f: f64, lo: f64, hi: f64, a: f64, c: f64| {
            let t = (-b * f / c).clamp(lo, hi);
            a * f * f + 2.0 * b * f * t + c * t * t
        };
        let q = edge(lo[0], lo[1], hi[1], a, c)
            .min(edge(hi[0], lo[1], hi[1], a, c))
            .min(edge(lo[1], lo[0], hi[0], c, a))
            .min(edge(hi[1], lo[0], hi[0], c, a));
        q <= limit
    }

    /// The tiles of `tiles` (columns, rows) the splat is binned to: those
    /// of its box that [`Projected::reaches`] keeps, row by row.
    pub fn tiles(&self, tiles: [u32; 2], alpha_threshold: f32) -> Vec<[u32; 2]> {
        let r = self.tile_range(tiles);
        (r[2]..r[3])
            .flat_map(|ty| (r[0]..r[1]).map(move |tx| [tx, ty]))
            .filter(|&t| self.reaches(t, alpha_threshold))
            .collect()
    }
}

/// gsplat's tile range of a box: `floor((m - r) / 16) .. ceil((m + r) / 16)`,
/// clamped to the grid.
pub fn tile_range(mean: [f64; 2], radius: [i32; 2], tiles: [u32; 2]) -> [u32; 4] {
    let t = TILE as f64;
    let clamp = |v: f64, hi: u32| v.clamp(0.0, hi as f64) as u32;
    [
        clamp(((mean[0] - radius[0] as f64) / t).floor(), tiles[0]),
        clamp(((mean[0] + radius[0] as f64) / t).ceil(), tiles[0]),
        clamp(((mean[1] - radius[1] as f64) / t).floor(), tiles[1]),
        clamp(((mean[1] + radius[1] as f64) / t).ceil(), tiles[1]),
    ]
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Rotation of a (w, x, y, z) quaternion, normalised first.
pub fn quat_rotation(q: [f32; 4]) -> DMat3 {
    let q = DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64);
    DMat3::from_quat(q / q.length())
}

/// 3D covariance `R S Sᵀ Rᵀ` of a splat.
pub fn covariance(quat: [f32; 4], log_scale: [f32; 3]) -> DMat3 {
    let r = quat_rotation(quat);
    let s = DVec3::new(
        (log_scale[0] as f64).exp(),
        (log_scale[1] as f64).exp(),
        (log_scale[2] as f64).exp(),
    );
    let m = DMat3::from_cols(r.x_axis * s.x, r.y_axis * s.y, r.z_axis * s.z);
    m * m.transpose()
}

/// Projects every splat through `camera` (culled ones get radius 0).
// The negated comparisons are how NaN fails every culling test.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub fn project(
    splats: &HostSplats,
    camera: &SplatCamera,
    options: &RenderOptions,
) -> Vec<Projected> {
    let (w, h) = (camera.size.width as f64, camera.size.height as f64);
    let degree = options
        .sh_degree
        .unwrap_or(splats.sh_degree)
        .min(splats.sh_degree);
    let k = sh_coeffs(splats.sh_degree);
    let centre = camera.centre();
    (0..splats.len())
        .map(|i| {
            let m = DVec3::from(splats.means[i].map(|v| v as f64));
            let p = camera.rotation * m + camera.translation;
            let mut out = Projected {
                depth: p.z,
                ..Default::default()
            };
            // Written so that NaN fails every test and is culled.
            if !(p.z > options.near as f64 && p.z < options.far as f64) {
                return out;
            }
            let cov = camera.rotation
                * covariance(splats.quats[i], splats.log_scales[i])
                * camera.rotation.transpose();
            let (fx, fy) = (camera.fx, camera.fy);
            let tan_x = 0.5 * w / fx;
            let tan_y = 0.5 * h / fy;
            let lim_x_pos = (w - camera.cx) / fx + 0.3 * tan_x;
            let lim_x_neg = camera.cx / fx + 0.3 * tan_x;
            let lim_y_pos = (h - camera.cy) / fy + 0.3 * tan_y;
            let lim_y_neg = camera.cy / fy + 0.3 * tan_y;
            let z = p.z;
            let tx = z * (p.x / z).clamp(-lim_x_neg, lim_x_pos);
            let ty = z * (p.y / z).clamp(-lim_y_neg, lim_y_pos);
            // J = [[fx/z, 0, -fx tx/z²], [0, fy/z, -fy ty/z²]].
            let j0 = DVec3::new(fx / z, 0.0, -fx * tx / (z * z));
            let j1 = DVec3::new(0.0, fy / z, -fy * ty / (z * z));
            let c00 = j0.dot(cov * j0);
            let c01 = j0.dot(cov * j1);
            let c11 = j1.dot(cov * j1);
            let det_raw = c00 * c11 - c01 * c01;
            let eps = options.eps2d as f64;
            let (a, b, c) = (c00 + eps, c01, c11 + eps);
            let det = a * c - b * b;
            if !(det > 0.0) {
                return out;
            }
            let compensation = (det_raw / det).max(0.0).sqrt();
            let mut opacity = sigmoid(splats.opacity_logits[i] as f64);
            if options.antialiased {
                opacity *= compensation;
            }
            if !(opacity >= options.alpha_threshold as f64) {
                return out;
            }
            let extent = if options.alpha_threshold > 0.0 {
                3.33f64.min((2.0 * (opacity / options.alpha_threshold as f64).ln()).sqrt())
            } else {
                3.33
            };
            let rx = (extent * a.sqrt()).ceil();
            let ry = (extent * c.sqrt()).ceil();
            let mean = [fx * p.x / z + camera.cx, fy * p.y / z + camera.cy];
            if !(mean[0] + rx > 0.0 && mean[0] - rx < w && mean[1] + ry > 0.0 && mean[1] - ry < h) {
                return out;
            }
            let dir = m - centre;
            let coeffs = &splats.sh[i * k * 3..(i + 1) * k * 3];
            let rgb = eval_sh(degree, coeffs, dir);
            let conic = [c / det, -b / det, a / det];
            // Poison (an infinite SH coefficient, an overflowing conic) is culled.
            let finite = |v: f64| (v as f32).is_finite();
            if !(rgb.iter().chain(&conic).chain(&mean).all(|&v| finite(v)) && finite(opacity)) {
                return out;
            }
            out.radius = [rx as i32, ry as i32];
            out.mean2d = mean;
            out.conic = conic;
            out.opacity = opacity;
            out.color = rgb.map(|v| (v + 0.5).max(0.0));
            out
        })
        .collect()
}

/// A rendered image: RGB, expected depth and alpha, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// `height x width x 3`, background included.
    pub rgb: Vec<f64>,
    /// Expected depth `Σ wᵢ zᵢ / Σ wᵢ` (0 where nothing was drawn).
    pub depth: Vec<f64>,
    /// `1 - T`.
    pub alpha: Vec<f64>,
}

/// Composites `projected` front to back into an image of `camera`'s size,
/// each pixel taking the splats binned to its tile ([`Projected::tiles`]),
/// in depth order (ties by index, as a stable sort leaves them).
pub fn rasterize(projected: &[Projected], camera: &SplatCamera, options: &RenderOptions) -> Image {
    let (w, h) = (camera.size.width, camera.size.height);
    let tiles = [w.div_ceil(TILE) as u32, h.div_ceil(TILE) as u32];
    let mut order: Vec<usize> = (0..projected.len())
        .filter(|&i| projected[i].visible())
        .collect();
    order.sort_by(|&a, &b| {
        (projected[a].depth as f32)
            .total_cmp(&(projected[b].depth as f32))
            .then(a.cmp(&b))
    });
    // Each tile's list in depth order, as the GPU's binning and sort leave it.
    let mut lists = vec![Vec::new(); (tiles[0] * tiles[1]) as usize];
    for &i in &order {
        for [tx, ty] in projected[i].tiles(tiles, options.alpha_threshold) {
            lists[(ty * tiles[0] + tx) as usize].push(i);
        }
    }
    let mut img = Image {
        width: w,
        height: h,
        rgb: vec![0.0; w * h * 3],
        depth: vec![0.0; w * h],
        alpha: vec![0.0; w * h],
    };
    for y in 0..h {
        for x in 0..w {
            let (tx, ty) = ((x / TILE) as u32, (y / TILE) as u32);
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let mut t = 1.0f64;
            let mut rgb = [0.0f64; 3];
            let mut depth = 0.0;
            let mut weight = 0.0;
            for &i in &lists[(ty * tiles[0] + tx) as usize] {
                let s = &projected[i];
                let (dx, dy) = (s.mean2d[0] - px, s.mean2d[1] - py);
                let sigma =
                    0.5 * (s.conic[0] * dx * dx + s.conic[2] * dy * dy) + s.conic[1] * dx * dy;
                if sigma < 0.0 {
                    continue;
                }
                let alpha = (s.opacity * (-sigma).exp()).min(options.max_alpha as f64);
                if alpha < options.alpha_threshold as f64 {
                    continue;
                }
                let next = t * (1.0 - alpha);
                if next <= options.transmittance_min as f64 {
                    break;
                }
                for (acc, c) in rgb.iter_mut().zip(s.color) {
                    *acc += c * alpha * t;
                }
                depth += s.depth * alpha * t;
                weight += alpha * t;
                t = next;
            }
            let p = y * w + x;
            for (c, acc) in rgb.iter().enumerate() {
                img.rgb[3 * p + c] = acc + t * options.background[c] as f64;
            }
            // Σ αᵢ Tᵢ, which is 1 - T.
            img.alpha[p] = weight;
            img.depth[p] = if weight > 0.0 { depth / weight } else { 0.0 };
        }
    }
    img
}

/// [`project`] then [`rasterize`].
pub fn render(splats: &HostSplats, camera: &SplatCamera, options: &RenderOptions) -> Image {
    rasterize(&project(splats, camera, options), camera, options)
}
