//! Synthetic RGB-D benchmark: a deterministic CPU ray caster (independent
//! of the splatting code) renders a room along a known camera path and
//! writes a TUM RGB-D folder: `rgb/`, 16-bit `depth/` (scale 5000),
//! `rgb.txt`, `depth.txt`, `groundtruth.txt` (camera to world) and
//! `calibration.txt`; optionally lens distortion and a second depth folder
//! corrupted like a learned depth model's output.

pub mod scene;

use std::path::{Path, PathBuf};

use glam::{DVec2, DVec3, Vec3};
use image::RgbImage;
use rayon::prelude::*;

use crate::datasets::tum::{write_calibration, CALIBRATION_FILE, DEPTH_SCALE};
use crate::fileio::{write_atomically, write_png, FileError, OutputFolder};
use crate::geometry::camera::{Camera, Distortion};
use crate::geometry::{DepthMap, DepthUnit};
use crate::geometry::{Pose, Trajectory};
use scene::{Cuboid, Material, Scene, Sphere};

/// Which sequence to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneKind {
    /// Every surface richly textured; the camera sweeps across the room.
    TexturedRoom,
    /// Plain walls, floor and ceiling, two textured objects; same sweep.
    TexturelessRoom,
    /// Textured room, the camera moving forward along the room.
    Forward,
    /// Textured room, the camera orbiting the objects in its middle.
    Orbit,
    /// The orbit closed and carried on past its start (1.1 turns, rising
    /// and widening a little), so the last frames see what the first saw
    /// from nearly the same place: a loop that sequential tracks, which
    /// never join frames far apart in time, cannot close.
    Loop,
}

/// What to render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthOptions {
    /// Scene and camera path.
    pub scene: SceneKind,
    /// Number of frames (the path is the same whatever the count).
    pub frames: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Render through [`lens_distortion`] (and record it in the calibration).
    pub distortion: bool,
    /// Also write `depth_corrupted/` and `depth_corrupted.txt`.
    pub corrupt_depth: bool,
}

/// The distortion `--distortion` renders with: moderate barrel distortion
/// with a little tangential component, invertible over the whole image.
pub fn lens_distortion() -> Distortion {
    Distortion {
        k1: 0.18,
        k2: -0.45,
        p1: 0.001,
        p2: -0.0015,
        k3: 0.25,
    }
}

/// The camera of a sequence: 525-pixel focal length at 640x480 (scaled to
/// the size), principal point at the centre, distortion if asked.
pub fn camera(options: &SynthOptions) -> Camera {
    let (w, h) = (options.width as f64, options.height as f64);
    Camera {
        width: options.width,
        height: options.height,
        fx: 525.0 * w / 640.0,
        fy: 525.0 * h / 480.0,
        cx: 0.5 * w - 0.5,
        cy: 0.5 * h - 0.5,
        distortion: if options.distortion {
            lens_distortion()
        } else {
            Distortion::default()
        },
    }
}

fn rich(seed: u32, scale: f32, colors: [[f32; 3]; 3]) -> Material {
    Material::Rich {
        seed,
        scale,
        colors,
    }
}

/// The scene of a sequence (world: y up, floor at y = −1.5).
pub fn scene(kind: SceneKind) -> Scene {
    let textured = kind != SceneKind::TexturelessRoom;
    let wall = |seed: u32, colors: [[f32; 3]; 3], flat: [f32; 3]| {
        if textured {
            rich(seed, 0.18, colors)
        } else {
            Material::Flat(flat)
        }
    };
    let walls = [
        wall(
            1,
            [[0.75, 0.3, 0.2], [0.95, 0.85, 0.4], [0.2, 0.2, 0.5]],
            [0.8, 0.78, 0.74],
        ),
        wall(
            2,
            [[0.2, 0.5, 0.7], [0.9, 0.9, 0.8], [0.6, 0.2, 0.3]],
            [0.78, 0.8, 0.76],
        ),
        wall(
            3,
            [[0.45, 0.3, 0.2], [0.75, 0.6, 0.4], [0.15, 0.1, 0.1]],
            [0.55, 0.5, 0.45],
        ),
        wall(
            4,
            [[0.85, 0.85, 0.8], [0.6, 0.65, 0.7], [0.95, 0.95, 0.9]],
            [0.9, 0.9, 0.88],
        ),
        wall(
            5,
            [[0.3, 0.6, 0.3], [0.9, 0.8, 0.6], [0.1, 0.3, 0.5]],
            [0.76, 0.76, 0.8],
        ),
        wall(
            6,
            [[0.6, 0.4, 0.7], [0.95, 0.7, 0.5], [0.2, 0.4, 0.3]],
            [0.8, 0.76, 0.76],
        ),
    ];
    let mut cuboids = vec![Cuboid {
        min: Vec3::new(-0.6, -1.5, -0.9),
        max: Vec3::new(0.4, -0.7, -0.1),
        material: rich(
            11,
            0.08,
            [[0.9, 0.5, 0.1], [0.2, 0.2, 0.8], [1.0, 1.0, 1.0]],
        ),
    }];
    let mut spheres = vec![Sphere {
        center: Vec3::new(0.9, -1.0, 0.6),
        radius: 0.5,
        material: rich(
            12,
            0.07,
            [[0.1, 0.6, 0.6], [0.95, 0.9, 0.3], [0.6, 0.1, 0.1]],
        ),
    }];
    if textured {
        cuboids.push(Cuboid {
            min: Vec3::new(1.8, -1.5, -3.2),
            max: Vec3::new(2.8, 0.2, -2.4),
            material: rich(
                13,
                0.1,
                [[0.5, 0.35, 0.2], [0.9, 0.75, 0.5], [0.3, 0.3, 0.3]],
            ),
        });
        cuboids.push(Cuboid {
            min: Vec3::new(-2.9, -1.5, 1.4),
            max: Vec3::new(-2.1, -0.4, 2.6),
            material: rich(
                14,
                0.09,
                [[0.2, 0.4, 0.2], [0.8, 0.9, 0.5], [0.9, 0.2, 0.5]],
            ),
        });
        spheres.push(Sphere {
            center: Vec3::new(-1.4, 0.7, -2.6),
            radius: 0.35,
            material: rich(
                15,
                0.06,
                [[0.8, 0.8, 0.2], [0.2, 0.3, 0.9], [0.1, 0.1, 0.1]],
            ),
        });
    }
    Scene {
        room_min: Vec3::new(-3.0, -1.5, -4.0),
        room_max: Vec3::new(3.0, 1.5, 4.0),
        walls,
        cuboids,
        spheres,
        light: Vec3::new(0.4, 0.8, 0.45).normalize(),
    }
}

/// The camera-to-world path of a sequence with `frames` poses, timestamps
/// 1 s + i / 30 s (to the microsecond).
pub fn trajectory(kind: SceneKind, frames: usize) -> Trajectory {
    let up = DVec3::Y;
    let mut t = Trajectory::default();
    for i in 0..frames {
        let s = if frames > 1 {
            i as f64 / (frames - 1) as f64
        } else {
            0.0
        };
        let tau = std::f64::consts::TAU;
        let (eye, target) = match kind {
            SceneKind::TexturedRoom | SceneKind::TexturelessRoom => (
                DVec3::new(-1.2 + 2.4 * s, 0.1 * (tau * s).sin(), 2.6 - 0.6 * s),
                DVec3::new(1.6 * (1.4 * s - 0.7), -0.6 + 0.3 * (3.0 * s).cos(), -1.0),
            ),
            SceneKind::Forward => (
                DVec3::new(
                    0.3 * (tau * s).sin(),
                    0.2 + 0.1 * (2.0 * tau * s).sin(),
                    3.2 - 4.5 * s,
                ),
                DVec3::new(0.5 * (tau * s).sin(), -0.1, -4.0),
            ),
            SceneKind::Orbit => {
                let a = 0.75 * tau * s;
                (
                    DVec3::new(0.2 + 2.0 * a.sin(), 0.4, 0.0 + 2.0 * a.cos()),
                    DVec3::new(0.2, -1.0, 0.0),
                )
            }
            SceneKind::Loop => {
                let a = 1.1 * tau * s;
                let r = 2.0 + 0.1 * s;
                (
                    DVec3::new(0.2 + r * a.sin(), 0.4 + 0.1 * s, r * a.cos()),
                    DVec3::new(0.2, -1.0, 0.0),
                )
            }
        };
        // Rounded to the microseconds the file names carry.
        t.timestamps
            .push(((1.0 + i as f64 / 30.0) * 1e6).round() / 1e6);
        t.poses.push(Pose::look_at(eye, target, up));
    }
    t
}

/// Normalised (undistorted) camera rays of every pixel's 2x2 subsamples
/// and of its centre, computed once per camera.
pub struct RayTable {
    camera: Camera,
    /// `width * height * 4` subsample rays, pixel by pixel.
    subsamples: Vec<Vec3>,
    /// `width * height` centre rays (depth is measured along these).
    centres: Vec<Vec3>,
}

impl RayTable {
    /// Undistorts every ray of `camera` (z = 1 in the camera frame).
    pub fn new(camera: &Camera) -> Self {
        let ray = |x: f64, y: f64| {
            let n = camera
                .normalise(DVec2::new(x, y))
                .expect("lens_distortion is invertible over the image");
            Vec3::new(n.x as f32, n.y as f32, 1.0)
        };
        let (w, h) = (camera.width, camera.height);
        let mut subsamples = Vec::with_capacity((w * h * 4) as usize);
        let mut centres = Vec::with_capacity((w * h) as usize);
        for v in 0..h {
            for u in 0..w {
                let (x, y) = (u as f64, v as f64);
                for (dx, dy) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                    subsamples.push(ray(x + dx, y + dy));
                }
                centres.push(ray(x, y));
            }
        }
        Self {
            camera: *camera,
            subsamples,
            centres,
        }
    }
}

/// Renders one view: 2x2-supersampled colour and centre-ray depth (z, metres).
pub fn render(scene: &Scene, rays: &RayTable, pose: &Pose) -> (RgbImage, DepthMap) {
    let (w, h) = (rays.camera.width, rays.camera.height);
    let r = pose.rotation.as_mat3();
    let origin = pose.translation.as_vec3();
    let mut image = RgbImage::new(w, h);
    let mut depth = vec![0.0f32; (w * h) as usize];
    for (k, (px, d)) in image.pixels_mut().zip(depth.iter_mut()).enumerate() {
        let mut sum = Vec3::ZERO;
        for s in &rays.subsamples[4 * k..4 * k + 4] {
            if let Some(hit) = scene.intersect(origin, r * *s) {
                sum += scene.shade(&hit);
            }
        }
        // sRGB-like encoding keeps dark textures visible.
        let c = (sum * 0.25).clamp(Vec3::ZERO, Vec3::ONE).powf(1.0 / 2.2) * 255.0;
        *px = image::Rgb([c.x.round() as u8, c.y.round() as u8, c.z.round() as u8]);
        // Ray direction has z = 1 in the camera frame, so t is the depth.
        if let Some(hit) = scene.intersect(origin, r * rays.centres[k]) {
            *d = hit.t;
        }
    }
    (
        image,
        DepthMap {
            width: w as usize,
            height: h as usize,
            data: depth,
            unit: DepthUnit::Metres,
        },
    )
}

fn unit_hash(a: u32, b: u32) -> f32 {
    let mut h = a.wrapping_mul(0x9e37_79b9) ^ b.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    (h as f32 + 0.5) / 4_294_967_296.0
}

/// Depth as a learned model might give it: a per-frame scale error (±15%),
/// a smooth low-frequency multiplicative bias (±8%) and 1% noise
/// (deterministic in `frame`).
pub fn corrupt_depth(depth: &DepthMap, frame: usize) -> DepthMap {
    let f = frame as f32;
    let scale = 1.0 + 0.15 * (1.7 * f + 0.3).sin();
    let phase = 2.3 * f;
    let (w, h) = (depth.width as f32, depth.height as f32);
    let data = depth
        .data
        .iter()
        .enumerate()
        .map(|(k, &d)| {
            if d <= 0.0 {
                return 0.0;
            }
            let (u, v) = ((k % depth.width) as f32 / w, (k / depth.width) as f32 / h);
            let bias = 0.08
                * (std::f32::consts::TAU * (0.7 * u + 0.4 * v) + phase).sin()
                * (2.0 * v - 0.5 + 0.3 * u).cos();
            // Box-Muller from two hashes: Gaussian noise.
            let (a, b) = (
                unit_hash(frame as u32, 2 * k as u32),
                unit_hash(frame as u32, 2 * k as u32 + 1),
            );
            let gauss = (-2.0 * a.ln()).sqrt() * (std::f32::consts::TAU * b).cos();
            (d * scale * (1.0 + bias) * (1.0 + 0.01 * gauss)).max(0.0)
        })
        .collect();
    DepthMap {
        width: depth.width,
        height: depth.height,
        data,
        unit: DepthUnit::Metres,
    }
}

/// What [`write_sequence`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthSummary {
    /// The dataset folder.
    pub root: PathBuf,
    /// Its camera.
    pub camera: Camera,
    /// Its ground-truth trajectory.
    pub trajectory: Trajectory,
}

/// Renders and writes a whole sequence into `out` (created if missing; a
/// folder `synth` did not make is refused, [`OutputFolder`]), frames split
/// over the machine's cores. Every file is written atomically.
pub fn write_sequence(out: &Path, options: &SynthOptions) -> Result<SynthSummary, FileError> {
    let mut folder = OutputFolder::open(out, None, "synth", false)?;
    let summary = write_sequence_in(&mut folder, options)?;
    folder.finish()?;
    Ok(summary)
}

/// [`write_sequence`] into an opened output folder: every file is claimed
/// there before it is written, so that the folder's [`OutputFolder::finish`]
/// removes the frames of an earlier, longer run (a frames-folder reader
/// would take them) and nothing else.
pub fn write_sequence_in(
    folder: &mut OutputFolder,
    options: &SynthOptions,
) -> Result<SynthSummary, FileError> {
    let out = &folder.path().to_path_buf();
    if options.frames == 0 || options.width < 8 || options.height < 8 {
        return Err(FileError::invalid(
            out,
            "need at least one frame of at least 8x8 pixels",
        ));
    }
    let cam = camera(options);
    let rays = RayTable::new(&cam);
    let world = scene(options.scene);
    let traj = trajectory(options.scene, options.frames);
    let names: Vec<String> = traj.timestamps.iter().map(|t| format!("{t:.6}")).collect();
    let mut folders = vec!["rgb", "depth"];
    if options.corrupt_depth {
        folders.push("depth_corrupted");
    }
    for n in &names {
        for f in &folders {
            folder.claim(&format!("{f}/{n}.png"))?;
        }
    }
    let lists: Vec<&str> = folders
        .iter()
        .map(|f| match *f {
            "rgb" => "rgb.txt",
            "depth" => "depth.txt",
            _ => "depth_corrupted.txt",
        })
        .chain(["groundtruth.txt", CALIBRATION_FILE])
        .collect();
    for l in lists {
        folder.claim(l)?;
    }
    (0..options.frames)
        .into_par_iter()
        .try_for_each(|i| -> Result<(), FileError> {
            let (rgb, depth) = render(&world, &rays, &traj.poses[i]);
            write_png(&out.join(format!("rgb/{}.png", names[i])), &rgb)?;
            depth.write_png(&out.join(format!("depth/{}.png", names[i])), DEPTH_SCALE)?;
            if options.corrupt_depth {
                corrupt_depth(&depth, i).write_png(
                    &out.join(format!("depth_corrupted/{}.png", names[i])),
                    DEPTH_SCALE,
                )?;
            }
            Ok(())
        })?;
    let list = |folder: &str, what: &str| {
        let mut s = format!(
            "# {what} (synthetic {:?})\n# timestamp filename\n",
            options.scene
        );
        for n in &names {
            s.push_str(&format!("{n} {folder}/{n}.png\n"));
        }
        s
    };
    write_atomically(&out.join("rgb.txt"), list("rgb", "color images").as_bytes())?;
    write_atomically(
        &out.join("depth.txt"),
        list("depth", "ground-truth depth maps").as_bytes(),
    )?;
    if options.corrupt_depth {
        write_atomically(
            &out.join("depth_corrupted.txt"),
            list(
                "depth_corrupted",
                "depth maps with scale error, bias and noise",
            )
            .as_bytes(),
        )?;
    }
    let mut gt = String::from("# ground truth trajectory (camera to world, OpenCV camera axes)\n");
    gt.push_str(&traj.to_tum());
    write_atomically(&out.join("groundtruth.txt"), gt.as_bytes())?;
    write_calibration(&out.join(CALIBRATION_FILE), &cam)?;
    Ok(SynthSummary {
        root: out.to_path_buf(),
        camera: cam,
        trajectory: traj,
    })
}
