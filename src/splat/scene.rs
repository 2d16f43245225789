//! Posed training images for the splat trainer, from a TUM RGB-D folder
//! (poses from `groundtruth.txt`, initial points from the depth maps), a
//! COLMAP text model, or a nerfstudio `transforms.json`. Distorted images
//! are undistorted into the pinhole camera first (the rasterizer is a
//! pinhole), and every camera leaves here in the splat convention
//! ([`SplatCamera`]: pixel centres at +0.5).

use std::path::{Path, PathBuf};

use glam::DVec3;
use image::RgbImage;

use super::camera::SplatCamera;
use crate::datasets::TumDataset;
use crate::export::{ColmapModel, NerfstudioTransforms};
use crate::fileio::FileError;
use crate::geometry::camera::{undistort_depth, undistort_image};
use crate::geometry::{Camera, DepthMap, Pose};

/// One posed image.
#[derive(Clone, Debug)]
pub struct View {
    /// The image's file stem (held-out renders are named after it).
    pub name: String,
    /// Its camera.
    pub camera: SplatCamera,
    /// The pixels (undistorted, downscaled).
    pub image: RgbImage,
    /// Depth along the optical axis per pixel of `image` (0 where unknown),
    /// when the input has depth maps: the trainer's depth term.
    pub depth: Option<Vec<f32>>,
}

impl View {
    /// This view with `depth`, taken by `camera` (the camera `make_view`
    /// was given: distortion included, full resolution), resampled onto the
    /// view's pixels by the nearest source pixel.
    pub fn with_depth(mut self, depth: &DepthMap, camera: &Camera) -> Self {
        let pinhole = camera.pinhole();
        let depth = if camera.distortion.is_none() {
            depth.clone()
        } else {
            undistort_depth(depth, camera, &pinhole)
        };
        if depth.width == 0 || depth.height == 0 {
            self.depth = None;
            return self;
        }
        let (w, h) = (self.image.width() as usize, self.image.height() as usize);
        let mut out = vec![0.0f32; w * h];
        for (i, v) in out.iter_mut().enumerate() {
            let x = ((i % w) as f64 + 0.5) * depth.width as f64 / w as f64;
            let y = ((i / w) as f64 + 0.5) * depth.height as f64 / h as f64;
            let (x, y) = (
                (x as usize).min(depth.width - 1),
                (y as usize).min(depth.height - 1),
            );
            *v = depth.at(x, y);
        }
        self.depth = Some(out);
        self
    }
}

/// Training views, an initial coloured point cloud, and the scene's extent.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Every view, in input order.
    pub views: Vec<View>,
    /// Points to initialise splats from (may be empty: random init).
    pub points: Vec<(DVec3, [f32; 3])>,
    /// INRIA's camera extent: 1.1 × the largest distance of a camera
    /// centre from their mean.
    pub extent: f32,
}

/// Which input a path is.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneSource {
    /// A TUM RGB-D folder (`rgb.txt`).
    Tum(PathBuf),
    /// A COLMAP model folder (`cameras`, `images`, `points3D`, as `.txt` or
    /// `.bin`) and the folder of its images.
    Colmap {
        /// The model.
        model: PathBuf,
        /// The images.
        images: PathBuf,
    },
    /// A nerfstudio `transforms.json`.
    Transforms(PathBuf),
}

impl SceneSource {
    /// Tells the input apart by its files; `images` overrides where a COLMAP
    /// model's images are (default: `images/` beside `sparse/`, or beside
    /// the model).
    pub fn detect(input: &Path, images: Option<&Path>) -> Result<Self, FileError> {
        if input.is_file() {
            return Ok(SceneSource::Transforms(input.to_path_buf()));
        }
        if input.join("transforms.json").is_file() {
            return Ok(SceneSource::Transforms(input.join("transforms.json")));
        }
        if input.join("rgb.txt").is_file() {
            return Ok(SceneSource::Tum(input.to_path_buf()));
        }
        if let Some(model) = ColmapModel::find(input) {
            // COLMAP's own layout is <scene>/images beside <scene>/sparse/0,
            // whichever of them the user names.
            let images = match images {
                Some(p) => p.to_path_buf(),
                None => [input.join("images"), model.join("images")]
                    .into_iter()
                    .chain(model.ancestors().skip(1).take(2).map(|a| a.join("images")))
                    .find(|p| p.is_dir())
                    .unwrap_or_else(|| input.join("images")),
            };
            return Ok(SceneSource::Colmap { model, images });
        }
        Err(FileError::invalid(
            input,
            "not a scene: expected a TUM RGB-D folder (rgb.txt), a COLMAP model (cameras, \
             images and points3D, .txt or .bin, also under sparse/0), or a nerfstudio \
             transforms.json",
        ))
    }
}

fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| name.to_string())
}

/// A posed image as stored. Its camera (a COLMAP model's, a
/// transforms.json's) describes the stored pixels, as COLMAP reads them, so
/// an EXIF orientation is not applied, but said.
fn read_image(path: &Path) -> Result<RgbImage, FileError> {
    use image::ImageDecoder;
    let bad = |e: String| FileError::invalid(path, format!("cannot read image: {e}"));
    let mut decoder = image::ImageReader::open(path)
        .map_err(|e| FileError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| FileError::io(path, e))?
        .into_decoder()
        .map_err(|e| bad(e.to_string()))?;
    if let Ok(o) = decoder.orientation() {
        if o != image::metadata::Orientation::NoTransforms {
            log::warn!(
                "{}: its EXIF orientation ({o:?}) is not applied: the camera model describes the \
                 stored pixels (as COLMAP reads them)",
                path.display()
            );
        }
    }
    Ok(image::DynamicImage::from_decoder(decoder)
        .map_err(|e| bad(e.to_string()))?
        .to_rgb8())
}

/// The view of `image` taken by `camera` at `pose`: undistorted into the
/// pinhole, downscaled by `factor`.
pub fn make_view(
    name: String,
    image: RgbImage,
    camera: &Camera,
    pose: &Pose,
    factor: usize,
) -> View {
    let pinhole = camera.pinhole();
    let image = if camera.distortion.is_none() {
        image
    } else {
        undistort_image(&image, camera, &pinhole)
    };
    let full = SplatCamera::from_camera(&pinhole, pose);
    let camera = full.downscaled(factor);
    let image = if factor > 1 {
        image::imageops::resize(
            &image,
            camera.size.width as u32,
            camera.size.height as u32,
            image::imageops::FilterType::Triangle,
        )
    } else {
        image
    };
    View {
        name,
        camera,
        image,
        depth: None,
    }
}

/// What [`Scene::load`] does with the images a model names that do not exist.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissingImages {
    /// Refuse the scene, naming them and how many (the default: a model
    /// whose images are not all there is often the wrong folder).
    Refuse,
    /// Train on the rest, saying how many were left out.
    Skip,
}

/// The images of `names` (relative to `dir`) that are not there, refused or
/// dropped as `missing` says; returns the indices to read.
fn present(
    dir: &Path,
    names: &[&str],
    model: &Path,
    missing: MissingImages,
) -> Result<Vec<usize>, FileError> {
    let (here, gone): (Vec<usize>, Vec<usize>) =
        (0..names.len()).partition(|&i| dir.join(names[i]).is_file());
    if gone.is_empty() {
        return Ok(here);
    }
    let shown: Vec<&str> = gone.iter().take(5).map(|&i| names[i]).collect();
    let what = format!(
        "{} of the {} images it names are not in {} ({}{})",
        gone.len(),
        names.len(),
        dir.display(),
        shown.join(", "),
        if gone.len() > shown.len() {
            ", ..."
        } else {
            ""
        }
    );
    match missing {
        MissingImages::Skip if !here.is_empty() => {
            log::warn!(
                "{}: {what}; training on the other {}",
                model.display(),
                here.len()
            );
            Ok(here)
        }
        _ => Err(FileError::invalid(
            model,
            format!(
                "{what}: point --images at their folder, or give --skip-missing-images to train \
                 on the rest"
            ),
        )),
    }
}

/// Refuses an image whose size is not its camera's.
fn check_size(
    pixels: &RgbImage,
    camera: &Camera,
    file: &Path,
    model: &Path,
) -> Result<(), FileError> {
    if pixels.dimensions() != (camera.width, camera.height) {
        return Err(FileError::invalid(
            file,
            format!(
                "the image is {}x{} but {} gives its camera as {}x{}: use the images the model \
                 was made from (not resized copies), or fix the camera",
                pixels.width(),
                pixels.height(),
                model.display(),
                camera.width,
                camera.height
            ),
        ));
    }
    Ok(())
}

impl Scene {
    /// Reads a scene from `source`, images downscaled `factor` times; at
    /// most `max_points` initial points; images the model names that do not
    /// exist are refused or skipped as `missing` says.
    pub fn load(
        source: &SceneSource,
        factor: usize,
        max_points: usize,
        missing: MissingImages,
    ) -> Result<Self, FileError> {
        let mut scene = match source {
            SceneSource::Tum(root) => Self::from_tum(root, factor, max_points)?,
            SceneSource::Colmap { model, images } => {
                let m = ColmapModel::read(model)?;
                let names: Vec<&str> = m.images.iter().map(|i| i.name.as_str()).collect();
                let images_file = ColmapModel::file(model, "images");
                let keep = present(images, &names, &images_file, missing)?;
                let mut views = Vec::new();
                for img in keep.iter().map(|&k| &m.images[k]) {
                    let camera = &m.camera_of(img, model)?;
                    let file = images.join(&img.name);
                    let pixels = read_image(&file)?;
                    check_size(&pixels, camera, &file, &ColmapModel::file(model, "cameras"))?;
                    views.push(make_view(
                        stem(&img.name),
                        pixels,
                        camera,
                        &img.pose,
                        factor,
                    ));
                }
                let points = m
                    .points
                    .iter()
                    .map(|p| (p.position, p.color.map(|c| c as f32 / 255.0)))
                    .collect();
                Self::new(views, points)
            }
            SceneSource::Transforms(path) => {
                let t = NerfstudioTransforms::read(path)?;
                let dir = path.parent().unwrap_or(Path::new("."));
                let names: Vec<&str> = t.frames.iter().map(|f| f.file_path.as_str()).collect();
                let keep = present(dir, &names, path, missing)?;
                let mut views = Vec::new();
                for f in keep.iter().map(|&k| &t.frames[k]) {
                    let file = dir.join(&f.file_path);
                    let pixels = read_image(&file)?;
                    check_size(&pixels, f.camera_or(&t.camera), &file, path)?;
                    views.push(make_view(
                        stem(&f.file_path),
                        pixels,
                        f.camera_or(&t.camera),
                        &f.pose,
                        factor,
                    ));
                }
                let points = match &t.ply_file_path {
                    Some(p) => crate::export::ply::read(&dir.join(p))?
                        .iter()
                        .map(|q| (q.position.as_dvec3(), q.color.map(|c| c as f32 / 255.0)))
                        .collect(),
                    None => Vec::new(),
                };
                Self::new(views, points)
            }
        };
        subsample(&mut scene.points, max_points);
        Ok(scene)
    }

    /// A scene of `views` and initial `points`, with its extent.
    pub fn new(views: Vec<View>, points: Vec<(DVec3, [f32; 3])>) -> Self {
        let extent = camera_extent(&views);
        Self {
            views,
            points,
            extent,
        }
    }

    fn from_tum(root: &Path, factor: usize, max_points: usize) -> Result<Self, FileError> {
        let data = TumDataset::open(root)?;
        let camera = data.camera;
        // Initial points from the depth maps of a spread of (at most 12) frames.
        let with_depth = data
            .frames
            .iter()
            .filter(|f| f.pose.is_some() && f.depth.is_some())
            .count();
        let per_frame = max_points / with_depth.clamp(1, 12);
        let stride = with_depth.div_ceil(12).max(1);
        let mut views = Vec::new();
        let mut points = Vec::new();
        let mut seen_depth = 0;
        for (i, f) in data.frames.iter().enumerate() {
            let Some(pose) = f.pose else {
                continue;
            };
            let image = data.read_rgb(i)?;
            let depth = data.read_depth(i)?;
            if let Some(d) = &depth {
                if seen_depth % stride == 0 {
                    points.extend(depth_points(d, &image, &camera, &pose, per_frame));
                }
                seen_depth += 1;
            }
            let view = make_view(
                stem(&f.rgb.to_string_lossy()),
                image,
                &camera,
                &pose,
                factor,
            );
            views.push(match &depth {
                Some(d) => view.with_depth(d, &camera),
                None => view,
            });
        }
        if views.is_empty() {
            return Err(FileError::invalid(
                &root.join("groundtruth.txt"),
                "no frame has a ground-truth pose: training needs posed frames",
            ));
        }
        Ok(Self::new(views, points))
    }

    /// Indices of the training and held-out views: every `every`-th view
    /// (0, every, 2·every, …) is held out, as 3DGS papers do; 0 holds out none.
    pub fn split(&self, every: usize) -> (Vec<usize>, Vec<usize>) {
        (0..self.views.len()).partition(|&i| every == 0 || i % every != 0)
    }
}

/// INRIA's `cameras_extent`: 1.1 × the largest distance from the mean
/// camera centre (at least a small positive value).
pub fn camera_extent(views: &[View]) -> f32 {
    if views.is_empty() {
        return 1.0;
    }
    let centres: Vec<DVec3> = views.iter().map(|v| v.camera.centre()).collect();
    let mean = centres.iter().sum::<DVec3>() / centres.len() as f64;
    let r = centres.iter().map(|c| c.distance(mean)).fold(0.0, f64::max);
    (1.1 * r).max(1e-3) as f32
}

/// Keeps an even spread of at most `max` points (every k-th).
fn subsample(points: &mut Vec<(DVec3, [f32; 3])>, max: usize) {
    if points.len() > max && max > 0 {
        let step = points.len() as f64 / max as f64;
        *points = (0..max)
            .map(|i| points[(i as f64 * step) as usize])
            .collect();
    }
}

/// About `count` coloured world points back-projected from `depth` (on an
/// even pixel grid) through `camera` at the camera-to-world `pose`: seeds
/// for splats where a depth map is known.
pub fn depth_points(
    depth: &crate::geometry::DepthMap,
    image: &RgbImage,
    camera: &Camera,
    pose: &Pose,
    count: usize,
) -> Vec<(DVec3, [f32; 3])> {
    let (w, h) = (depth.width, depth.height);
    let step = ((w * h) as f64 / count.max(1) as f64)
        .sqrt()
        .ceil()
        .max(1.0) as usize;
    let mut out = Vec::new();
    for y in (step / 2..h).step_by(step) {
        for x in (step / 2..w).step_by(step) {
            let z = depth.at(x, y) as f64;
            let Some(p) = camera.lift(glam::DVec2::new(x as f64, y as f64), z) else {
                continue;
            };
            let c = image.get_pixel(x as u32, y as u32).0;
            out.push((
                pose.rotation * p + pose.translation,
                c.map(|v| v as f32 / 255.0),
            ));
        }
    }
    out
}
