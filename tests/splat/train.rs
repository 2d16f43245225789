//! The trainer on a synthetic scene with exact poses: held-out PSNR must rise
//! from a grey start well above what the start gives; the depth term must
//! bring misplaced splats onto the depth maps; densification and the MCMC
//! relocation change the set as their rules say; a checkpoint resumes.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use splatting_tapir::splat::loss::Target;
use splatting_tapir::splat::metrics::{depth_abs_rel, psnr, to_unit};
use splatting_tapir::splat::scene::{MissingImages, Scene, SceneSource};
use splatting_tapir::splat::train::{
    relocated, view_for_step, DefaultStrategy, DepthWeight, McmcStrategy, Strategy, TrainConfig,
    Trainer,
};
use splatting_tapir::splat::{checkpoint, HostSplats, Rasterizer, Splats};

use crate::common::ctx;

fn synth_scene(dir: &std::path::Path, frames: usize) -> Scene {
    let summary = crate::common::textured_room(&dir.join("room"), frames, (80, 60), false);
    Scene::load(
        &SceneSource::Tum(summary.root),
        1,
        6000,
        MissingImages::Refuse,
    )
    .unwrap()
}

fn held_out_psnr(trainer: &Trainer, scene: &Scene, test: &[usize]) -> f64 {
    let rast: Rasterizer = trainer.rasterizer(ctx());
    let mut total = 0.0;
    for &i in test {
        let v = &scene.views[i];
        let r = rast.render(ctx(), trainer.splats(), &v.camera).unwrap();
        let rgb: Vec<f64> = r
            .rgb
            .to_vec(ctx())
            .unwrap()
            .iter()
            .map(|&x| x as f64)
            .collect();
        total += psnr(&rgb, &to_unit(&v.image));
    }
    total / test.len() as f64
}

/// The colour targets of the views `ids`.
fn upload_targets(scene: &Scene, ids: &[usize]) -> Vec<Target> {
    ids.iter()
        .map(|&i| Target::upload(ctx(), &scene.views[i].image).unwrap())
        .collect()
}

/// Trains `steps` steps over the training views.
fn train(trainer: &mut Trainer, scene: &Scene, train: &[usize], targets: &[Target], steps: usize) {
    for _ in 0..steps {
        let k = view_for_step(trainer.config.seed, trainer.steps(), train.len());
        trainer
            .step(ctx(), &scene.views[train[k]].camera, &targets[k], false)
            .unwrap();
        trainer.refine(ctx()).unwrap();
    }
}

#[test]
fn held_out_psnr_rises_from_a_grey_start() {
    const STEPS: usize = 240;
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 24);
    let (train_ids, test) = scene.split(8);
    assert_eq!(test, vec![0, 8, 16]);
    // Geometry from the depth points, colour unknown (all grey): the PSNR
    // has to come from training, not from the initialisation.
    let grey: Vec<(DVec3, [f32; 3])> = scene.points.iter().map(|p| (p.0, [0.5; 3])).collect();
    let init = HostSplats::from_points(&grey, 0);
    let config = TrainConfig {
        iterations: STEPS,
        sh_degree: 1,
        sh_every: STEPS / 2,
        strategy: Strategy::Default(DefaultStrategy {
            refine_start: STEPS / 4,
            refine_every: STEPS / 4,
            ..DefaultStrategy::default()
        }),
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    let targets = upload_targets(&scene, &train_ids);
    let before = held_out_psnr(&trainer, &scene, &test);
    train(&mut trainer, &scene, &train_ids, &targets, STEPS);
    let after = held_out_psnr(&trainer, &scene, &test);
    eprintln!(
        "held-out PSNR {before:.2} -> {after:.2} dB, {} -> {} splats",
        init.len(),
        trainer.splats().len
    );
    assert!(
        before < 16.0,
        "the grey start is already good ({before:.2} dB)"
    );
    // Measured 29.44 dB after 240 steps (lavapipe, 2026-12-23); float
    // atomics move it by a few tenths between runs.
    assert!(
        after > 27.5,
        "held-out PSNR only {after:.2} dB after {STEPS} steps"
    );
    assert_ne!(trainer.splats().len, init.len(), "densification never ran");
}

/// Mean held-out depth AbsRel of the trainer's renders against the views'
/// depth maps.
fn held_out_depth_error(trainer: &Trainer, scene: &Scene, test: &[usize]) -> f64 {
    let rast: Rasterizer = trainer.rasterizer(ctx());
    let mut total = 0.0;
    for &i in test {
        let v = &scene.views[i];
        let r = rast.render(ctx(), trainer.splats(), &v.camera).unwrap();
        let known = v.depth.as_ref().expect("TUM views carry their depth maps");
        total += depth_abs_rel(&r.depth.to_vec(ctx()).unwrap(), known).unwrap();
    }
    total / test.len() as f64
}

#[test]
fn the_depth_term_pulls_misplaced_splats_onto_the_depth_maps() {
    const STEPS: usize = 120;
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 16);
    let (train_ids, test) = scene.split(8);
    assert!(scene.views.iter().all(|v| v.depth.is_some()));
    // The depth points pushed along their rays by up to ±35 % from the
    // first camera's centre: colour can be fitted from the wrong depths
    // (the views are close), the depth maps say where the surfaces are.
    let centre = scene.views[0].camera.centre();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let moved: Vec<(DVec3, [f32; 3])> = scene
        .points
        .iter()
        .map(|&(p, c)| (centre + (p - centre) * rng.random_range(0.65..1.35), c))
        .collect();
    let init = HostSplats::from_points(&moved, 0);
    let run = |depth_weight: DepthWeight| {
        let config = TrainConfig {
            iterations: STEPS,
            sh_degree: 0,
            depth_weight,
            ..TrainConfig::default()
        };
        let mut trainer = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
        let targets: Vec<Target> = train_ids
            .iter()
            .map(|&i| {
                let v = &scene.views[i];
                Target::upload_with_depth(ctx(), &v.image, v.depth.as_deref()).unwrap()
            })
            .collect();
        let before = held_out_depth_error(&trainer, &scene, &test);
        train(&mut trainer, &scene, &train_ids, &targets, STEPS);
        let after = held_out_depth_error(&trainer, &scene, &test);
        (before, after, held_out_psnr(&trainer, &scene, &test))
    };
    let (start, without, psnr_without) = run(DepthWeight::OFF);
    let (_, with, psnr_with) = run(DepthWeight::default());
    eprintln!(
        "held-out depth AbsRel {start:.4} at the start; after {STEPS} steps {without:.4} \
         without the depth term ({psnr_without:.2} dB), {with:.4} with it ({psnr_with:.2} dB)"
    );
    assert!(start > 0.05, "the start is already right ({start:.4})");
    // Measured after 120 steps: 0.2785 at the start, 0.1515 without, 0.1147
    // with (photometric consistency across the views alone already halves
    // the start's error; the depth term takes a quarter more off).
    assert!(
        with < 0.85 * without,
        "the depth term gave depth AbsRel {with:.4}, no better than {without:.4} without it"
    );
    assert!(
        psnr_with > psnr_without - 1.0,
        "the depth term cost colour: {psnr_with:.2} vs {psnr_without:.2} dB"
    );
}

#[test]
fn a_resumed_run_continues_where_the_checkpoint_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 8);
    let (train_ids, _) = scene.split(0);
    let init = HostSplats::from_points(&scene.points, 0);
    let config = TrainConfig {
        iterations: 40,
        ..TrainConfig::default()
    };
    let targets = upload_targets(&scene, &train_ids);
    let mut straight = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    train(&mut straight, &scene, &train_ids, &targets, 20);
    let mut first = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    train(&mut first, &scene, &train_ids, &targets, 10);
    let path = dir.path().join("checkpoint.safetensors");
    checkpoint::save(&path, &first.state(ctx()).unwrap()).unwrap();
    let state = checkpoint::load(&path).unwrap();
    assert_eq!(
        state,
        first.state(ctx()).unwrap(),
        "the checkpoint round-trips"
    );
    let mut resumed = Trainer::resume(ctx(), &state, scene.extent, config).unwrap();
    assert_eq!(resumed.steps(), 10);
    train(&mut resumed, &scene, &train_ids, &targets, 10);
    let a = straight.splats().download(ctx()).unwrap();
    let b = resumed.splats().download(ctx()).unwrap();
    // Float atomics add in any order: equal up to rounding.
    let diff = a
        .means
        .iter()
        .flatten()
        .zip(b.means.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-4, "resumed means differ by {diff}");
    // A damaged checkpoint is refused with the file named.
    std::fs::write(&path, b"not a checkpoint").unwrap();
    let e = checkpoint::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("checkpoint.safetensors") && e.contains("delete it"),
        "{e}"
    );
}

#[test]
fn mcmc_keeps_the_budget_and_relocation_preserves_opacity() {
    for (o, k) in [(0.3f64, 1usize), (0.7, 2), (0.95, 5)] {
        let (o_new, factor) = relocated(o, k);
        assert!(
            (1.0 - (1.0 - o_new).powi(k as i32) - o).abs() < 1e-12,
            "composite opacity"
        );
        if k == 1 {
            assert!((o_new - o).abs() < 1e-15 && (factor - 1.0).abs() < 1e-12);
        } else {
            assert!(factor > 0.0 && factor.is_finite());
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 8);
    let (train_ids, _) = scene.split(0);
    let mut init = HostSplats::from_points(&scene.points, 0);
    // A third of the splats dead from the start.
    for (i, l) in init.opacity_logits.iter_mut().enumerate() {
        if i % 3 == 0 {
            *l = -9.0;
        }
    }
    let cap = init.len() + init.len() / 40;
    let config = TrainConfig {
        iterations: 1000,
        strategy: Strategy::Mcmc(McmcStrategy {
            cap,
            refine_start: 20,
            refine_every: 20,
            ..McmcStrategy::default()
        }),
        ..TrainConfig::default()
    };
    let targets = upload_targets(&scene, &train_ids);
    let mut trainer = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    train(&mut trainer, &scene, &train_ids, &targets, 60);
    let host = trainer.splats().download(ctx()).unwrap();
    assert!(
        host.len() <= cap,
        "{} splats over the cap {cap}",
        host.len()
    );
    assert!(host.len() > init.len(), "the set never grew");
    let dead = host
        .opacity_logits
        .iter()
        .filter(|&&l| 1.0 / (1.0 + (-l).exp()) < 0.005)
        .count();
    assert!(
        dead < init.len() / 10,
        "{dead} dead splats were not relocated"
    );
    let gpu = Splats::upload(ctx(), &host).unwrap();
    assert_eq!(gpu.len, host.len());
}

#[test]
fn splat_and_render_commands_write_their_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::textured_room(&dir.path().join("room"), 8, (64, 48), false).root;
    let out = dir.path().join("out");
    let bin = env!("CARGO_BIN_EXE_splatting-tapir");
    let o = std::process::Command::new(bin)
        .args([
            "splat",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args([
            "--iterations",
            "30",
            "--eval-every",
            "4",
            "--sh-degree",
            "1",
            "--max-points",
            "2000",
        ])
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["test_views"], 2, "frames 0 and 4 held out");
    assert_eq!(metrics["iterations"], 30);
    assert!(metrics["psnr"].as_f64().unwrap() > 15.0, "{metrics}");
    let test = metrics["test"].as_array().unwrap();
    for t in test {
        let name = t["frame"].as_str().unwrap();
        assert!(out.join(format!("renders/test/{name}.png")).exists());
    }
    let splats = splatting_tapir::splat::ply::read_ply(&out.join("splats.ply")).unwrap();
    assert_eq!(splats.sh_degree, 1);
    assert_eq!(splats.len() as u64, metrics["splats"].as_u64().unwrap());
    assert!(out.join("checkpoint.safetensors").exists());
    // Rendering the same PLY from the ground-truth trajectory.
    let views = dir.path().join("views");
    let o = std::process::Command::new(bin)
        .args([
            "render",
            out.join("splats.ply").to_str().unwrap(),
            "--cameras",
        ])
        .arg(data.join("groundtruth.txt"))
        .args([
            "--intrinsics",
            data.join("calibration.txt").to_str().unwrap(),
            "--size",
            "64x48",
            "--out",
        ])
        .arg(&views)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Its progress, a line a tenth of the way (issue 30), to the last view.
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("render: 8/8 views, "), "{log}");
    assert!(log.contains(" views/s, 0 s left"), "{log}");
    // Eight views, beside render's journal of what it wrote.
    let pngs = std::fs::read_dir(&views)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(pngs, 8);
    let img = image::open(views.join("frame_000000.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(img.dimensions(), (64, 48));
    // Through COLMAP's binary model, as COLMAP wrote it (pycolmap; issue 29):
    // a view per image, named after it.
    let colmap =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/colmap/models/bin");
    let from_bin = dir.path().join("from_bin");
    let o = std::process::Command::new(bin)
        .args([
            "render",
            out.join("splats.ply").to_str().unwrap(),
            "--cameras",
        ])
        .arg(&colmap)
        .arg("--out")
        .arg(&from_bin)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Folders in an image's name are kept (a rig's cam0/ and cam1/).
    for name in ["0001", "left/0002", "frame 3", "0004", "0005", "0006"] {
        let img = image::open(from_bin.join(format!("{name}.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (64, 48), "{name}");
    }
    // A trajectory without intrinsics is refused, saying what is missing.
    let o = std::process::Command::new(bin)
        .args([
            "render",
            out.join("splats.ply").to_str().unwrap(),
            "--cameras",
        ])
        .arg(data.join("groundtruth.txt"))
        .arg("--out")
        .arg(&views)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--intrinsics"));
}

#[test]
fn mcmc_noise_moves_faint_splats_and_leaves_opaque_ones() {
    use splatting_tapir::splat::train::LearningRates;
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 4);
    let mut init = HostSplats::from_points(&scene.points[..200], 0);
    for (i, l) in init.opacity_logits.iter_mut().enumerate() {
        *l = if i % 2 == 0 { 6.0 } else { -7.0 }; // 0.9975 and 0.0009
    }
    let config = TrainConfig {
        iterations: 10,
        // A tiny means rate: Adam barely moves them, the noise (noise_lr x rate) does.
        lr: LearningRates {
            means_init: 1e-9,
            means_final: 1e-9,
            ..LearningRates::default()
        },
        strategy: Strategy::Mcmc(McmcStrategy {
            refine_start: 1000,
            ..McmcStrategy::default()
        }),
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    let target = Target::upload(ctx(), &scene.views[0].image).unwrap();
    trainer
        .step(ctx(), &scene.views[0].camera, &target, false)
        .unwrap();
    let after = trainer.splats().download(ctx()).unwrap();
    let moved = |i: usize| {
        (0..3)
            .map(|k| (after.means[i][k] - init.means[i][k]).abs())
            .fold(0.0f32, f32::max)
    };
    let opaque = (0..200).step_by(2).map(moved).fold(0.0f32, f32::max);
    let faint = (1..200).step_by(2).map(moved).sum::<f32>() / 100.0;
    assert!(
        faint > 100.0 * opaque.max(1e-12),
        "faint splats moved {faint}, opaque ones {opaque}"
    );
    assert!(after.means.iter().flatten().all(|v| v.is_finite()));
}

/// The densification schedule scales with the run: INRIA's stops are for
/// 30,000 steps, so a run of 60 with resets every 30 densifies until step
/// 30 (half, as 15,000 of 30,000) and resets there only — not on its last
/// step, which left every splat at opacity 0.01 (a black render: 5 dB held
/// out on a real phone video trained 3,000 steps, resets every 3,000).
#[test]
fn a_short_run_does_not_end_on_an_opacity_reset() {
    use splatting_tapir::splat::train::scaled_stop;
    assert_eq!(scaled_stop(15_000, 30_000), 15_000);
    assert_eq!(scaled_stop(15_000, 60_000), 15_000);
    assert_eq!(scaled_stop(15_000, 7_000), 3_500);
    assert_eq!(scaled_stop(15_000, 3_000), 1_500);
    assert_eq!(scaled_stop(25_000, 3_000), 2_500);
    let dir = tempfile::tempdir().unwrap();
    let scene = synth_scene(dir.path(), 4);
    let (train_ids, _) = scene.split(0);
    let init = HostSplats::from_points(&scene.points, 0);
    let config = TrainConfig {
        iterations: 60,
        strategy: Strategy::Default(DefaultStrategy {
            refine_start: 10,
            refine_every: 10,
            reset_every: 30,
            ..DefaultStrategy::default()
        }),
        ..TrainConfig::default()
    };
    let targets = upload_targets(&scene, &train_ids);
    let mut trainer = Trainer::new(ctx(), &init, scene.extent, config).unwrap();
    train(&mut trainer, &scene, &train_ids, &targets, 60);
    let host = trainer.splats().download(ctx()).unwrap();
    let opaque = host
        .opacity_logits
        .iter()
        .filter(|&&l| 1.0 / (1.0 + (-l).exp()) > 0.02)
        .count();
    eprintln!("{opaque} of {} splats above opacity 0.02", host.len());
    // After the reset at 30, thirty steps bring splats back up (measured
    // 20,965 of 34,426, 61 %); ending on the reset leaves none.
    assert!(
        opaque * 4 > host.len(),
        "{opaque} of {} splats above opacity 0.02",
        host.len()
    );
}
