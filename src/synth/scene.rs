//! Scene geometry and procedural materials for the synthetic benchmark: a
//! box-shaped room with boxes and spheres inside, ray cast exactly, with
//! view-independent (Lambertian) shading so every view of a surface point
//! has the same colour.

use glam::Vec3;

/// A surface's colour pattern, evaluated at world positions (solid texture).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// One colour: no texture to track.
    Flat([f32; 3]),
    /// Multi-octave value noise mixed with a checker and stripes.
    Rich {
        /// Noise seed.
        seed: u32,
        /// Feature size, metres.
        scale: f32,
        /// Base, noise and checker colours.
        colors: [[f32; 3]; 3],
    },
}

/// What a ray hits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance in units of the ray direction's length).
    pub t: f32,
    /// World position.
    pub point: Vec3,
    /// Unit normal facing the ray.
    pub normal: Vec3,
    /// The surface's material.
    pub material: Material,
}

/// An axis-aligned box seen from outside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cuboid {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
    /// Material of all faces.
    pub material: Material,
}

/// A sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre.
    pub center: Vec3,
    /// Radius.
    pub radius: f32,
    /// Material.
    pub material: Material,
}

/// A room (seen from inside) with objects.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Room's minimum corner.
    pub room_min: Vec3,
    /// Room's maximum corner.
    pub room_max: Vec3,
    /// Materials of the walls: −x, +x, −y (floor), +y (ceiling), −z, +z.
    pub walls: [Material; 6],
    /// Boxes.
    pub cuboids: Vec<Cuboid>,
    /// Spheres.
    pub spheres: Vec<Sphere>,
    /// Direction towards the light (unit).
    pub light: Vec3,
}

fn hash(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xff_ffff) as f32 / 16_777_215.0
}

/// Smooth 3D value noise in [0, 1].
fn value_noise(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let (x, y, z) = (f.x as i32, f.y as i32, f.z as i32);
    let r = p - f;
    let s = r * r * (Vec3::splat(3.0) - 2.0 * r);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let c = |dx, dy, dz| hash(x + dx, y + dy, z + dz, seed);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), s.x);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), s.x);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), s.x);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

impl Material {
    /// Albedo (linear 0..1 RGB) at a world position.
    pub fn albedo(&self, p: Vec3) -> Vec3 {
        match *self {
            Material::Flat(c) => Vec3::from(c),
            Material::Rich {
                seed,
                scale,
                colors,
            } => {
                let q = p / scale;
                let n = 0.55 * value_noise(q, seed)
                    + 0.3 * value_noise(2.1 * q, seed + 1)
                    + 0.15 * value_noise(4.3 * q, seed + 2);
                let c = (q * 0.25).floor();
                let checker = ((c.x + c.y + c.z) as i32).rem_euclid(2) as f32;
                let stripes = 0.5 + 0.5 * (q.x * 1.7 + q.y * 0.9 - q.z * 1.3).sin();
                let (base, noise, check) = (
                    Vec3::from(colors[0]),
                    Vec3::from(colors[1]),
                    Vec3::from(colors[2]),
                );
                let mixed = base.lerp(noise, n.clamp(0.0, 1.0));
                mixed.lerp(check, 0.35 * checker) * (0.8 + 0.2 * stripes)
            }
        }
    }
}

impl Scene {
    /// Nearest surface along `origin + t * dir`, t > 0.
    pub fn intersect(&self, origin: Vec3, dir: Vec3) -> Option<Hit> {
        let mut best: Option<(f32, Vec3, Material)> = None;
        let mut take = |t: f32, normal: Vec3, m: Material| {
            if t > 1e-4 && best.is_none_or(|b| t < b.0) {
                best = Some((t, normal, m));
            }
        };
        // Room walls from inside: the exit through each axis.
        for axis in 0..3 {
            let d = dir[axis];
            if d.abs() < 1e-12 {
                continue;
            }
            let (bound, wall, normal_sign) = if d > 0.0 {
                (self.room_max[axis], 2 * axis + 1, -1.0)
            } else {
                (self.room_min[axis], 2 * axis, 1.0)
            };
            let mut n = Vec3::ZERO;
            n[axis] = normal_sign;
            take((bound - origin[axis]) / d, n, self.walls[wall]);
        }
        for b in &self.cuboids {
            let inv = dir.recip();
            let t0 = (b.min - origin) * inv;
            let t1 = (b.max - origin) * inv;
            let (near, far) = (t0.min(t1), t0.max(t1));
            let t_near = near.max_element();
            if t_near <= far.min_element() && t_near > 0.0 {
                let axis = if near.x == t_near {
                    0
                } else if near.y == t_near {
                    1
                } else {
                    2
                };
                let mut n = Vec3::ZERO;
                n[axis] = -dir[axis].signum();
                take(t_near, n, b.material);
            }
        }
        for s in &self.spheres {
            let oc = origin - s.center;
            let a = dir.length_squared();
            let half_b = oc.dot(dir);
            let c = oc.length_squared() - s.radius * s.radius;
            let disc = half_b * half_b - a * c;
            if disc >= 0.0 {
                let t = (-half_b - disc.sqrt()) / a;
                let p = origin + t * dir;
                take(t, (p - s.center) / s.radius, s.material);
            }
        }
        best.map(|(t, normal, material)| Hit {
            t,
            point: origin + t * dir,
            normal,
            material,
        })
    }

    /// Shaded colour (0..1) of a hit: albedo × (ambient + diffuse).
    pub fn shade(&self, hit: &Hit) -> Vec3 {
        let diffuse = hit.normal.dot(self.light).max(0.0);
        hit.material.albedo(hit.point) * (0.45 + 0.55 * diffuse)
    }
}
