//! The learned path (TAPIR + Depth-Anything metric) of `splatting-tapir run`
//! end to end through the binary, on checkpoints with the official tensor
//! names and seeded random values, at small sizes. Its poses mean nothing;
//! that it loads both networks through the real loaders, tracks in linked
//! chunks, writes every output, and resumes from its stages does.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use splatting_tapir::depth::{ConfigSource, DepthEstimator, DepthKind, Version};
use splatting_tapir::gpu::synthetic;
use splatting_tapir::track::{TapirConfig, TapirVariant, Temporal};

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// A TAPIR checkpoint of seeded random values whose occlusion and
/// uncertainty outputs are constant and low: a random network otherwise
/// calls almost every point occluded off its query frame, and nothing would
/// reach the later stages. Positions stay the random network's.
fn write_visible_tapir(path: &Path) {
    let config = TapirConfig::new(TapirVariant::Tapir, Temporal::Offline);
    let mut tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)> = config
        .tensors()
        .into_iter()
        .map(|(name, shape)| {
            let n = shape.iter().product();
            let v = synthetic::Init::standard(&name, &shape).values(&name, crate::track::SEED, n);
            (name, (shape, v))
        })
        .collect();
    let mut set = |name: &str, f: &dyn Fn(usize, &mut f32)| {
        let (shape, v) = tensors.get_mut(name).unwrap_or_else(|| panic!("{name}"));
        let row = shape[1..].iter().product::<usize>().max(1);
        v.iter_mut().enumerate().for_each(|(i, x)| f(i / row, x));
    };
    // The cost-volume head's (occlusion, expected distance) logits: -10.
    set("torch_cost_volume_track_mods.occ_out.weight", &|_, x| {
        *x = 0.0
    });
    set("torch_cost_volume_track_mods.occ_out.bias", &|_, x| {
        *x = -10.0
    });
    // The refinement's updates of those two (mixer outputs 2 and 3): none.
    set("torch_pips_mixer.linear_1.weight", &|r, x| {
        if r == 2 || r == 3 {
            *x = 0.0
        }
    });
    set("torch_pips_mixer.linear_1.bias", &|r, x| {
        if r == 2 || r == 3 {
            *x = 0.0
        }
    });
    synthetic::write_f32(path, &tensors).unwrap();
}

#[test]
fn tapir_and_depth_anything_run_to_splats_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    // Frames only (no depth, no calibration): the learned path's input.
    let data = crate::common::textured_room(&dir.path().join("room"), 7, (96, 64), false).root;
    let tapir = dir.path().join("tapir.safetensors");
    write_visible_tapir(&tapir);
    let depth_dir = dir.path().join("depth-anything");
    std::fs::create_dir(&depth_dir).unwrap();
    let depth = crate::depth::tiny_metric_checkpoint(&depth_dir);
    let out = dir.path().join("out");
    let run = || {
        let o = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .arg("run")
            .arg(data.join("rgb"))
            .arg("--out")
            .arg(&out)
            .arg("--track-weights")
            .arg(&tapir)
            .arg("--depth-weights")
            .arg(&depth)
            .args(["--intrinsics", "80,80,47.5,31.5", "--depth-size", "56"])
            .args(["--points", "48", "--chunk", "4", "--chunk-overlap", "1"])
            .args(["--query-every", "2", "--iterations", "20"])
            // Random networks give random geometry: keep every point GNC
            // would otherwise reject, so the later stages have something.
            .args(["--noise-bound", "1e6", "--neighbours", "0"])
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let log = run();
    assert!(log.contains("tracker: TAPIR"), "{log}");
    assert!(log.contains("depth: Depth-Anything"), "{log}");
    assert!(log.contains("intrinsics: --intrinsics"), "{log}");
    let first = report(&out);
    // Chunks [0, 4), [3, 7), linked on frame 3.
    assert_eq!(first["tracks"]["chunks"], 2, "{first}");
    assert!(first["tracks"]["linked_across_chunks"].as_u64().unwrap() > 0);
    assert_eq!(first["reused"]["tracks"], false);
    assert_eq!(first["reused"]["depth"], false);
    for f in [
        "report.json",
        "trajectory.txt",
        "points.ply",
        "transforms.json",
        "sparse/0/cameras.txt",
        "sparse/0/images.txt",
        "sparse/0/points3D.txt",
        "splats.ply",
        "stages/tracks/chunk-0000/tracks.npy",
        "stages/tracks/chunk-0001/ids.npy",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // One depth map per frame, in the model's metric range.
    let maps: Vec<_> = std::fs::read_dir(out.join("stages/depth"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "npy"))
        .collect();
    assert_eq!(maps.len(), 7);
    // Each is the library's prediction for that frame, at the size asked for.
    let mut estimator = DepthEstimator::load(
        crate::common::ctx(),
        &depth,
        ConfigSource::Infer(Version::V2, DepthKind::Relative),
    )
    .unwrap();
    estimator.preprocess.target = 56;
    for map in &maps[..2] {
        let (shape, z) = splatting_tapir::npy::decode_f32(&std::fs::read(map).unwrap()).unwrap();
        assert_eq!(shape, vec![64, 96]);
        let stem = map.file_stem().unwrap().to_str().unwrap();
        let frame = image::open(data.join(format!("rgb/{stem}.png")))
            .unwrap()
            .to_rgb8();
        let expected = estimator.predict(crate::common::ctx(), &frame).unwrap();
        let worst = z
            .iter()
            .zip(&expected.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{stem}: off by {worst} m");
    }
    // The camera given is the one exported (COLMAP puts pixel centres at
    // half-integers, so OpenCV's cx 47.5 is its 48).
    let cameras = std::fs::read_to_string(out.join("sparse/0/cameras.txt")).unwrap();
    assert!(cameras.contains("PINHOLE 96 64 80 80 48 32"), "{cameras}");
    // A second run reuses the tracks, the depth, the splats and the
    // fly-through (issue 30: it was rendered again on every run).
    let trajectory = std::fs::read(out.join("trajectory.txt")).unwrap();
    assert_eq!(first["reused"]["flythrough"], false, "{first}");
    let video = std::fs::read(out.join("flythrough.mp4")).unwrap();
    let log = run();
    assert!(log.contains("fly-through: reusing"), "{log}");
    assert!(
        !log.contains("fly-through: 12/120"),
        "rendered again: {log}"
    );
    let again = report(&out);
    for stage in ["tracks", "depth", "splats", "flythrough"] {
        assert_eq!(again["reused"][stage], true, "{stage}: {again}");
    }
    assert_eq!(std::fs::read(out.join("flythrough.mp4")).unwrap(), video);
    assert_eq!(
        std::fs::read(out.join("trajectory.txt")).unwrap(),
        trajectory
    );
}
