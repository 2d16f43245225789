//! Gaussian splatting: the CPU reference against gsplat 1.5.3's PyTorch
//! functions (fixtures from tools/splat_fixtures.py), then the GPU kernels
//! against the reference.

mod loss;
mod ply;
pub(crate) mod project;
mod rasterize;
mod reference;
mod scene;
mod train;

use glam::{DMat3, DVec3};
use splatting_tapir::geometry::ImageSize;
use splatting_tapir::splat::{HostSplats, SplatCamera};

pub(super) use crate::common::Fixture;

impl Fixture {
    /// A splat fixture.
    pub fn load(name: &str) -> Self {
        Self::load_from("splat", name)
    }

    /// The camera of a projection fixture.
    pub fn camera(&self) -> SplatCamera {
        let v = self.get("viewmat");
        let k = self.get("K");
        let rotation = DMat3::from_cols(
            DVec3::new(v[0], v[4], v[8]),
            DVec3::new(v[1], v[5], v[9]),
            DVec3::new(v[2], v[6], v[10]),
        );
        SplatCamera {
            size: ImageSize::new(self.meta("width") as usize, self.meta("height") as usize),
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            rotation,
            translation: DVec3::new(v[3], v[7], v[11]),
        }
    }

    /// The splats of a projection fixture (SH degree 0, colour unused).
    pub fn splats(&self) -> HostSplats {
        let n = self.get("means").len() / 3;
        let f32s = |name: &str| -> Vec<f32> { self.get(name).iter().map(|&v| v as f32).collect() };
        let means = f32s("means");
        let log_scales = f32s("log_scales");
        let quats = f32s("quats");
        HostSplats {
            means: means.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            log_scales: log_scales.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            quats: quats.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
            opacity_logits: self
                .get("opacities")
                .iter()
                .map(|&o| splatting_tapir::splat::splats::logit(o as f32))
                .collect(),
            sh_degree: 0,
            sh: vec![0.0; n * 3],
        }
    }
}

/// max |a - b| / max(max |b|, floor).
pub(super) fn rel_max(a: &[f64], b: &[f64], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(floor, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}
