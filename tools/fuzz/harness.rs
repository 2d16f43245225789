//! What each fuzz target feeds to which parser. Shared by the cargo-fuzz
//! targets (`fuzz_targets/*.rs`, nightly) and by the stable regression test
//! that replays the committed corpora (`tests/fuzz.rs`), so a corpus entry
//! checks in CI exactly what it checked under the fuzzer.
//!
//! Every parser must return `Ok` or an error with a message naming the file;
//! it must never panic, hang, or allocate without bound.

use std::path::{Path, PathBuf};

use splatting_tapir::datasets::kitti::{read_times, KittiCalibration, KittiCamera};
use splatting_tapir::datasets::tum::{read_calibration, read_file_list};
use splatting_tapir::depth::DepthConfig;
use splatting_tapir::export::{ply as points_ply, ColmapModel, NerfstudioTransforms};
use splatting_tapir::geometry::{DepthMap, ImageSize, Trajectory};
use splatting_tapir::gpu::Weights;
use splatting_tapir::npy;
use splatting_tapir::pipeline::cache::StageCache;
use splatting_tapir::pipeline::features::decode_observations;
use splatting_tapir::splat::checkpoint;
use splatting_tapir::splat::ply as splat_ply;
use splatting_tapir::track::{check_queries, read_queries};
use splatting_tapir::view::script::parse_script;

/// The target names, as the fuzz binaries and corpus folders are named.
pub const TARGETS: &[&str] = &[
    "npy",
    "safetensors",
    "splat_ply",
    "points_ply",
    "trajectory",
    "calibration",
    "kitti_calibration",
    "colmap",
    "colmap_binary",
    "transforms",
    "depth_config",
    "queries",
    "tum_file_list",
    "kitti_times",
    "stage_cache",
    "checkpoint",
    "depth_png",
    "view_script",
    "sift_observations",
];

/// A scratch folder per process: parsers that take paths read from it.
fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("splatting-tapir-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

fn file(name: &str, data: &[u8]) -> PathBuf {
    let p = scratch().join(name);
    std::fs::write(&p, data).expect("scratch file");
    p
}

/// An error's message must say which file it is about.
fn named<E: std::fmt::Display>(r: Result<impl Sized, E>, path: &Path) {
    if let Err(e) = r {
        let msg = e.to_string();
        let name = path.file_name().unwrap().to_string_lossy();
        assert!(msg.contains(&*name), "error without the file name: {msg}");
    }
}

/// Runs target `name` on `data`.
pub fn run(name: &str, data: &[u8]) {
    match name {
        "npy" => {
            let _ = npy::decode_f32(data);
        }
        "safetensors" => {
            let p = file("w.safetensors", data);
            match Weights::open(&p) {
                Ok(w) => {
                    for t in w.names() {
                        let shape = w.shape_of(&t).expect("listed tensor has a shape");
                        // Only small tensors: the header may claim any shape.
                        if shape
                            .iter()
                            .try_fold(1usize, |a, &d| a.checked_mul(d))
                            .is_some_and(|n| n <= 1 << 20)
                        {
                            named(w.host(&t, &shape), &p);
                        }
                    }
                }
                Err(e) => named(Err::<(), _>(e), &p),
            }
        }
        "splat_ply" => {
            let p = PathBuf::from("scene.ply");
            named(splat_ply::decode_ply(data, &p), &p);
        }
        "points_ply" => {
            let p = file("points.ply", data);
            named(points_ply::read(&p), &p);
        }
        "trajectory" => {
            let text = String::from_utf8_lossy(data);
            let p = PathBuf::from("poses.txt");
            named(Trajectory::parse_tum(&text, &p), &p);
            named(Trajectory::parse_kitti(&text, &p), &p);
        }
        "calibration" => {
            let p = file("calibration.txt", data);
            named(read_calibration(&p, 640, 480), &p);
        }
        "kitti_calibration" => {
            let p = file("calib.txt", data);
            match KittiCalibration::read(&p) {
                Ok(c) => {
                    for i in 0..4 {
                        let _ = c.camera(i, 1241, 376);
                    }
                    let _ = (
                        c.baseline(KittiCamera::Gray),
                        c.baseline(KittiCamera::Color),
                    );
                }
                Err(e) => named(Err::<(), _>(e), &p),
            }
        }
        "colmap" => {
            // Three files split at NUL bytes: cameras, images, points.
            let dir = scratch().join("colmap");
            std::fs::create_dir_all(&dir).expect("colmap folder");
            let mut parts = data.splitn(3, |&b| b == 0);
            for name in ["cameras.txt", "images.txt", "points3D.txt"] {
                std::fs::write(dir.join(name), parts.next().unwrap_or(b"")).expect("colmap file");
            }
            if let Err(e) = ColmapModel::read(&dir) {
                let msg = e.to_string();
                assert!(msg.contains(".txt"), "error without the file name: {msg}");
            }
        }
        "colmap_binary" => {
            // Three files: two little-endian u16 lengths (cameras.bin,
            // images.bin), then their bytes, the rest being points3D.bin.
            let dir = scratch().join("colmap_binary");
            std::fs::create_dir_all(&dir).expect("colmap folder");
            let len = |i: usize| {
                data.get(i..i + 2)
                    .map_or(0, |b| u16::from_le_bytes([b[0], b[1]]) as usize)
            };
            let body = data.get(4..).unwrap_or(b"");
            let (cameras, rest) = body.split_at(len(0).min(body.len()));
            let (images, points) = rest.split_at(len(2).min(rest.len()));
            for (name, bytes) in [
                ("cameras.bin", cameras),
                ("images.bin", images),
                ("points3D.bin", points),
            ] {
                std::fs::write(dir.join(name), bytes).expect("colmap file");
            }
            if let Err(e) = ColmapModel::read(&dir) {
                let msg = e.to_string();
                assert!(msg.contains(".bin"), "error without the file name: {msg}");
            }
        }
        "tum_file_list" => {
            let p = file("rgb.txt", data);
            named(read_file_list(&p), &p);
        }
        "kitti_times" => {
            let p = file("times.txt", data);
            named(read_times(&p), &p);
        }
        "sift_observations" => {
            // The first byte sets the frame count; a cache it cannot read
            // is `None` (matched again), never a panic or a huge allocation.
            if let Some((&t, rest)) = data.split_first() {
                let _ = decode_observations(rest, 1 + t as usize);
            }
        }
        "stage_cache" => {
            // A stage's journal as a killed or damaged run left it, opened
            // for the inputs whose key the seed journals carry; then every
            // output it names is asked for, as a re-run does.
            let dir = scratch().join("stage");
            std::fs::create_dir_all(&dir).expect("stage folder");
            std::fs::write(dir.join("poses.cache"), data).expect("journal");
            match StageCache::open(&dir, "poses", &serde_json::json!({"frames": 3})) {
                Ok(cache) => {
                    for line in String::from_utf8_lossy(data).lines() {
                        if let Some(name) = line.rsplit(' ').next() {
                            let _ = cache.read(name);
                        }
                    }
                }
                Err(e) => named(Err::<(), _>(e), &dir.join("poses.cache")),
            }
        }
        "checkpoint" => {
            let p = file("checkpoint.safetensors", data);
            named(checkpoint::load(&p), &p);
        }
        "depth_png" => {
            let p = file("depth.png", data);
            named(DepthMap::read_png(&p, 5000.0), &p);
        }
        "view_script" => {
            let p = file("script.txt", data);
            named(parse_script(&p), &p);
        }
        "transforms" => {
            let p = file("transforms.json", data);
            named(NerfstudioTransforms::read(&p), &p);
        }
        "depth_config" => {
            let text = String::from_utf8_lossy(data);
            let p = PathBuf::from("config.json");
            named(DepthConfig::from_hf_json(&text, &p), &p);
        }
        "queries" => {
            let p = file("queries.npy", data);
            match read_queries(&p) {
                Ok(q) => named(check_queries(&q, 50, ImageSize::new(64, 48), &p), &p),
                Err(e) => named(Err::<(), _>(e), &p),
            }
        }
        other => panic!("no fuzz target '{other}'"),
    }
}
