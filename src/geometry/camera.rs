//! Pinhole camera with OpenCV's radial-tangential ("plumb bob") distortion:
//! projection, iterative undistortion, lifting pixels with depth to 3D, and
//! resampling whole images to a distortion-free camera.
//!
//! Conventions are OpenCV's: pixel (u, v) with u along x (columns), v along y
//! (rows), the centre of the top-left pixel at (0, 0); camera frame x right,
//! y down, z forward.

use glam::{DVec2, DVec3};
use image::RgbImage;

/// OpenCV distortion coefficients (k1, k2, p1, p2, k3).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    /// Radial r² coefficient.
    pub k1: f64,
    /// Radial r⁴ coefficient.
    pub k2: f64,
    /// Tangential coefficient.
    pub p1: f64,
    /// Tangential coefficient.
    pub p2: f64,
    /// Radial r⁶ coefficient.
    pub k3: f64,
}

impl Distortion {
    /// OpenCV's coefficients in its order `k1, k2, p1, p2, k3`, as
    /// calibration files list them; missing trailing ones are zero.
    pub fn from_coefficients(c: &[f64]) -> Self {
        let d = |i: usize| c.get(i).copied().unwrap_or(0.0);
        Self {
            k1: d(0),
            k2: d(1),
            p1: d(2),
            p2: d(3),
            k3: d(4),
        }
    }

    /// Whether all coefficients are zero.
    pub fn is_none(&self) -> bool {
        *self == Distortion::default()
    }

    /// Distorts normalised image coordinates (x/z, y/z).
    pub fn apply(&self, p: DVec2) -> DVec2 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        DVec2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::apply`] by Newton iterations on the 2x2
    /// Jacobian (OpenCV's fixed-point scheme converges slowly for strong
    /// distortion). Returns `None` if it does not converge to `tol`.
    pub fn remove(&self, distorted: DVec2, tol: f64) -> Option<DVec2> {
        if self.is_none() {
            return Some(distorted);
        }
        let mut p = distorted;
        for _ in 0..50 {
            let f = self.apply(p) - distorted;
            if f.length() < tol {
                return Some(p);
            }
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3); // d radial / d r2
            let j00 = radial + 2.0 * x * x * d_radial + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j01 = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j10 = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j11 = radial + 2.0 * y * y * d_radial + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-15 || !det.is_finite() {
                return None;
            }
            p -= DVec2::new(j11 * f.x - j01 * f.y, -j10 * f.x + j00 * f.y) / det;
        }
        ((self.apply(p) - distorted).length() < tol).then_some(p)
    }
}

/// Pinhole intrinsics and distortion of one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl Camera {
    /// Refuses a camera that cannot be right, whatever file it came from
    /// (COLMAP, transforms.json, calibration.txt, `--intrinsics`): a zero
    /// size, a focal length that is not a positive finite number (a negative
    /// one mirrors the image), a principal point or distortion that is not
    /// finite. The message says what is wrong; callers name the file.
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("image size {}x{}", self.width, self.height));
        }
        let tiny = 1e-6 * self.width.max(self.height) as f64;
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !f.is_finite() || f <= tiny {
                return Err(format!(
                    "focal length {name} = {f}: it must be a positive number of pixels (a \
                     negative one mirrors the image)"
                ));
            }
        }
        let d = self.distortion;
        if ![self.cx, self.cy, d.k1, d.k2, d.p1, d.p2, d.k3]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err("a principal point or distortion coefficient is not finite".into());
        }
        Ok(())
    }

    /// What about a valid camera is implausible enough to say: a principal
    /// point far outside the image, or radial distortion that folds back
    /// (stops growing with the radius) inside the image's corners, where
    /// undistortion is ambiguous and poses come out wrong however certified.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        let (w, h) = (self.width as f64, self.height as f64);
        if self.cx < -0.25 * w || self.cx > 1.25 * w || self.cy < -0.25 * h || self.cy > 1.25 * h {
            out.push(format!(
                "the principal point ({:.1}, {:.1}) is far outside the {}x{} image",
                self.cx, self.cy, self.width, self.height
            ));
        }
        let d = self.distortion;
        // The distorted radius r·(1 + k1 r² + k2 r⁴ + k3 r⁶) must grow with
        // r out to the farthest corner (normalised coordinates).
        let corner = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .iter()
            .map(|&(x, y)| {
                (((x - self.cx) / self.fx).powi(2) + ((y - self.cy) / self.fy).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        let slope = |r: f64| {
            let r2 = r * r;
            1.0 + 3.0 * d.k1 * r2 + 5.0 * d.k2 * r2 * r2 + 7.0 * d.k3 * r2 * r2 * r2
        };
        if let Some(k) = (1..=100).find(|&k| slope(corner * k as f64 / 100.0) <= 0.0) {
            out.push(format!(
                "the radial distortion (k1 {}, k2 {}, k3 {}) stops growing at {:.0} % of the way \
                 to the image's corner: check the calibration (its units, its order k1,k2,p1,p2,k3)",
                d.k1, d.k2, d.k3, k
            ));
        }
        out
    }

    /// A distortion-free camera with horizontal field of view `fov_x_deg`,
    /// square pixels and the principal point at the image centre: the default
    /// when nothing better is known (a guess; callers should warn).
    pub fn from_fov(width: u32, height: u32, fov_x_deg: f64) -> Self {
        let fx = 0.5 * width as f64 / (0.5 * fov_x_deg.to_radians()).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * width as f64 - 0.5,
            cy: 0.5 * height as f64 - 0.5,
            distortion: Distortion::default(),
        }
    }

    /// The default when a video comes with no calibration: focal length
    /// 1.2 × the larger image side (COLMAP's prior, about 45° across the
    /// longer side), principal point at the centre, no distortion. The
    /// caller should say it guessed ([`Camera::guess_warning`]): poses and
    /// metric depth both depend on it.
    pub fn guess(width: u32, height: u32) -> Self {
        let f = 1.2 * width.max(height) as f64;
        let fov_x = 2.0 * (0.5 * width as f64 / f).atan().to_degrees();
        Self::from_fov(width, height, fov_x)
    }

    /// What [`Camera::guess`] assumed, for a warning.
    pub fn guess_warning(&self) -> String {
        format!(
            "no intrinsics given for {}x{} frames: assuming focal length {:.1} px ({:.1}° \
             horizontal field of view), centred principal point, no distortion",
            self.width,
            self.height,
            self.fx,
            2.0 * (0.5 * self.width as f64 / self.fx).atan().to_degrees()
        )
    }

    /// The same intrinsics and size without distortion.
    pub fn pinhole(&self) -> Camera {
        Camera {
            distortion: Distortion::default(),
            ..*self
        }
    }

    /// Projects a camera-frame point to pixels (distortion applied);
    /// `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        if p.z <= 0.0 {
            return None;
        }
        let d = self.distortion.apply(DVec2::new(p.x / p.z, p.y / p.z));
        Some(DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy))
    }

    /// Pixel to undistorted normalised coordinates (x/z, y/z), to 1e-12.
    pub fn normalise(&self, pixel: DVec2) -> Option<DVec2> {
        let d = DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        self.distortion.remove(d, 1e-12)
    }

    /// Where a distorted pixel would be seen by the same camera without distortion.
    pub fn undistort_pixel(&self, pixel: DVec2) -> Option<DVec2> {
        self.normalise(pixel)
            .map(|n| DVec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy))
    }

    /// The 3D point at `depth` along the ray of `pixel` (z = depth, the
    /// convention of depth maps such as TUM's and Depth-Anything's metric output).
    pub fn lift(&self, pixel: DVec2, depth: f64) -> Option<DVec3> {
        if !(depth.is_finite() && depth > 0.0) {
            return None;
        }
        let n = self.normalise(pixel)?;
        Some(DVec3::new(n.x * depth, n.y * depth, depth))
    }
}

/// Bilinear sample of a row-major `width x height` depth map at a sub-pixel
/// position (pixel centres at integers). Returns `None` when any of the four
/// neighbours is invalid (0, negative, NaN or infinite) or outside the map:
/// blending a valid depth with a hole would invent a surface.
pub fn sample_depth(depth: &[f32], width: usize, height: usize, pixel: DVec2) -> Option<f64> {
    if !(pixel.x.is_finite() && pixel.y.is_finite()) || pixel.x < 0.0 || pixel.y < 0.0 {
        return None;
    }
    let (x0, y0) = (pixel.x.floor() as usize, pixel.y.floor() as usize);
    let (fx, fy) = (pixel.x - x0 as f64, pixel.y - y0 as f64);
    // On the last row/column the far neighbour has zero weight; reuse the near one.
    let x1 = if fx > 0.0 { x0 + 1 } else { x0 };
    let y1 = if fy > 0.0 { y0 + 1 } else { y0 };
    if x1 >= width || y1 >= height {
        return None;
    }
    let at = |x: usize, y: usize| -> Option<f64> {
        let v = depth[y * width + x];
        (v.is_finite() && v > 0.0).then_some(v as f64)
    };
    let (d00, d10, d01, d11) = (at(x0, y0)?, at(x1, y0)?, at(x0, y1)?, at(x1, y1)?);
    Some((1.0 - fy) * ((1.0 - fx) * d00 + fx * d10) + fy * ((1.0 - fx) * d01 + fx * d11))
}

/// Bilinear sample of an RGB image at a sub-pixel position (pixel centres at
/// integers); `None` outside the image.
pub fn sample_rgb(image: &RgbImage, pixel: DVec2) -> Option<[f64; 3]> {
    let (w, h) = (image.width() as f64, image.height() as f64);
    if !(pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x <= w - 1.0 && pixel.y <= h - 1.0) {
        return None;
    }
    let (x0, y0) = (pixel.x.floor() as u32, pixel.y.floor() as u32);
    let (x1, y1) = (
        (x0 + 1).min(image.width() - 1),
        (y0 + 1).min(image.height() - 1),
    );
    let (fx, fy) = (pixel.x - x0 as f64, pixel.y - y0 as f64);
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let at = |x: u32, y: u32| image.get_pixel(x, y)[c] as f64;
        *o = (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x1, y0))
            + fy * ((1.0 - fx) * at(x0, y1) + fx * at(x1, y1));
    }
    Some(out)
}

/// Resamples a depth map taken with `camera` as the distortion-free `target`
/// camera would see it, as [`undistort_image`] does for colour but with the
/// nearest source pixel: interpolating across an object's edge would invent
/// depths that lie on neither surface. Depth along the optical axis does not
/// change (the camera frame is the same); unmapped pixels are 0 (unknown).
pub fn undistort_depth(
    depth: &crate::geometry::DepthMap,
    camera: &Camera,
    target: &Camera,
) -> crate::geometry::DepthMap {
    let (tw, th) = (target.width as usize, target.height as usize);
    let mut data = vec![0.0f32; tw * th];
    for (i, out) in data.iter_mut().enumerate() {
        let n = DVec3::new(
            ((i % tw) as f64 - target.cx) / target.fx,
            ((i / tw) as f64 - target.cy) / target.fy,
            1.0,
        );
        if let Some(p) = camera.project(n) {
            let (x, y) = (p.x.round(), p.y.round());
            if x >= 0.0 && y >= 0.0 && (x as usize) < depth.width && (y as usize) < depth.height {
                *out = depth.at(x as usize, y as usize);
            }
        }
    }
    crate::geometry::DepthMap {
        width: tw,
        height: th,
        data,
        unit: depth.unit,
    }
}

/// Resamples `image`, taken with `camera` (distortion included), as the
/// distortion-free `target` camera would see it: each target pixel's ray is
/// projected through `camera` and the source is sampled bilinearly. Target
/// pixels whose ray lands outside the source are black. Pass
/// `camera.pinhole()` to keep K, or another K to zoom out and keep the corners.
pub fn undistort_image(image: &RgbImage, camera: &Camera, target: &Camera) -> RgbImage {
    let mut out = RgbImage::new(target.width, target.height);
    for (u, v, px) in out.enumerate_pixels_mut() {
        let n = DVec3::new(
            (u as f64 - target.cx) / target.fx,
            (v as f64 - target.cy) / target.fy,
            1.0,
        );
        let sample = camera.project(n).and_then(|p| sample_rgb(image, p));
        if let Some(c) = sample {
            *px = image::Rgb(c.map(|x| x.round().clamp(0.0, 255.0) as u8));
        }
    }
    out
}
