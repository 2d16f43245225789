//! What a run writes and what it may delete (issue 27): `pipeline::run::run`
//! called as a library with `RunOptions` makes every output README lists,
//! the fly-through included; a re-run into the same folder that writes less
//! removes the earlier run's extra outputs and nothing of the user's; a
//! folder the command did not make is refused; a run killed while training
//! its splats resumes from the trainer's checkpoint.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use splatting_tapir::fileio::{OutputFolder, JOURNAL};
use splatting_tapir::pipeline::input::InputOptions;
use splatting_tapir::pipeline::run::{run, RunOptions, Until};
use splatting_tapir::pipeline::splats::SplatOptions;
use splatting_tapir::pipeline::tracks::TrackStageOptions;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("RUST_BACKTRACE");
    c
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| {
            r.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn the_library_run_writes_every_output_and_a_shorter_rerun_leaves_no_stale_one() {
    let tmp = tempfile::tempdir().unwrap();
    let room = crate::common::textured_room(&tmp.path().join("room"), 12, (96, 72), false).root;
    let out = tmp.path().join("out");
    let options = RunOptions {
        tracks: TrackStageOptions {
            points: 400,
            ..TrackStageOptions::default()
        },
        splats: SplatOptions {
            iterations: 12,
            sh_degree: 0,
            // Trained at 48x36: the held-out renders are too.
            downscale: Some(2),
            ..SplatOptions::default()
        },
        ..RunOptions::default()
    };
    let mut lines = Vec::new();
    let report = run(crate::common::ctx(), &room, &out, &options, &mut |l| {
        lines.push(l.to_string())
    })
    .unwrap_or_else(|e| panic!("{e}\n{}", lines.join("\n")));
    // The fly-through says where it is, a line a tenth of the way (issue 30).
    let flythrough: Vec<&String> = lines
        .iter()
        .filter(|l| l.starts_with("fly-through: "))
        .collect();
    assert_eq!(flythrough.len(), 10, "{lines:#?}");
    assert!(
        flythrough[9].starts_with("fly-through: 120/120 frames, "),
        "{lines:#?}"
    );
    let posed = report.posed;
    assert!(posed >= 10, "{posed} posed: {}", lines.join("\n"));
    assert_eq!(posed + report.unposed.len(), 12);
    // Every output README lists.
    for f in [
        "report.json",
        "trajectory.txt",
        "trajectory.eval.png",
        "sparse/0/cameras.txt",
        "sparse/0/images.txt",
        "sparse/0/points3D.txt",
        "transforms.json",
        "points.ply",
        "splats.ply",
        "flythrough.mp4",
    ] {
        assert!(out.join(f).is_file(), "{f} missing: {}", lines.join("\n"));
        assert!(
            report.outputs.iter().any(|o| o == f),
            "{f} not in the report's outputs {:?}",
            report.outputs
        );
    }
    assert_eq!(names(&out.join("images")).len(), posed);
    // Every 8th frame held out: frames 0 and 8.
    let renders = names(&out.join("renders/test"));
    assert_eq!(renders.len(), 2);
    let render = image::open(out.join("renders/test").join(&renders[0])).unwrap();
    assert_eq!((render.width(), render.height()), (48, 36), "{renders:?}");
    assert!(
        lines
            .iter()
            .any(|l| l.contains("downscaled 2 times (48x36")),
        "{lines:?}"
    );
    let psnr = report.splat_quality.unwrap().0;
    // A black render scores about 9 dB against these frames.
    assert!(psnr > 12.0, "held-out PSNR {psnr}");
    // The fly-through decodes to its 120 frames.
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(out.join("flythrough.mp4"))
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), "120");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(json["seconds"]["flythrough"].as_f64().is_some(), "{json}");
    assert_eq!(json["unposed_frames"], serde_json::json!([]));

    // The user's own files in the folder, one of them in images/.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::write(out.join("images/mine.png"), "mine").unwrap();
    // A shorter re-run that stops at the poses: the splats, renders and
    // video of the first run would show another scene than images.txt.
    let shorter = RunOptions {
        input: InputOptions {
            max_frames: Some(9),
            ..InputOptions::default()
        },
        until: Until::Poses,
        ..options.clone()
    };
    let mut lines = Vec::new();
    let report = run(crate::common::ctx(), &room, &out, &shorter, &mut |l| {
        lines.push(l.to_string())
    })
    .unwrap();
    assert!(report.posed >= 8, "{} posed", report.posed);
    for gone in ["splats.ply", "flythrough.mp4", "renders"] {
        assert!(!out.join(gone).exists(), "stale {gone} left");
    }
    let images = names(&out.join("images"));
    assert_eq!(images.len(), report.posed + 1, "{images:?}"); // the frames and the user's
    assert!(images.contains(&"mine.png".to_string()));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("removed") && l.contains("earlier run")),
        "{lines:?}"
    );
    // The stage caches stay: the first run's splats are reused by a third
    // run like it.
    assert!(out.join("stages/splats/splats.ply").exists());
}

#[test]
fn a_folder_the_command_did_not_make_is_refused_and_kept_whole() {
    let tmp = tempfile::tempdir().unwrap();
    // A user's dataset: number-named frames and the TUM lists, as synth writes them.
    let theirs = tmp.path().join("dataset");
    std::fs::create_dir_all(theirs.join("rgb")).unwrap();
    std::fs::write(theirs.join("rgb/1.000000.png"), "a frame").unwrap();
    std::fs::write(theirs.join("rgb/1234.000000.png"), "another").unwrap();
    std::fs::write(theirs.join("rgb.txt"), "1.0 rgb/1.000000.png\n").unwrap();
    let synth = |out: &Path, frames: &str, extra: &[&str]| {
        let o = bin()
            .args([
                "synth",
                "--scene",
                "textured-room",
                "--width",
                "32",
                "--height",
                "24",
            ])
            .args(["--frames", frames, "--out"])
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, stderr) = synth(&theirs, "3", &[]);
    assert_eq!(code, Some(1), "{stderr}");
    for words in ["dataset", "not empty", "rgb", "--overwrite"] {
        assert!(stderr.contains(words), "'{words}' not in: {stderr}");
    }
    assert_eq!(
        std::fs::read_to_string(theirs.join("rgb/1.000000.png")).unwrap(),
        "a frame"
    );
    assert_eq!(
        std::fs::read_to_string(theirs.join("rgb.txt")).unwrap(),
        "1.0 rgb/1.000000.png\n"
    );
    // demo refuses the same way, before rendering anything.
    let demo = tmp.path().join("demo");
    std::fs::create_dir_all(demo.join("input/rgb")).unwrap();
    std::fs::write(demo.join("input/rgb/1.png"), "mine").unwrap();
    let o = bin().arg("demo").arg("--out").arg(&demo).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("not empty"), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(demo.join("input/rgb/1.png")).unwrap(),
        "mine"
    );

    // synth's own folder: a shorter re-run removes the frames it no longer
    // writes, and only those (a number-named file of the user's stays).
    let own = tmp.path().join("own");
    assert_eq!(synth(&own, "5", &[]).0, Some(0));
    assert_eq!(names(&own.join("rgb")).len(), 5);
    std::fs::write(own.join("rgb/9999.000000.png"), "mine").unwrap();
    let (code, stderr) = synth(&own, "3", &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let rgb = names(&own.join("rgb"));
    assert_eq!(rgb.len(), 4, "{rgb:?}");
    assert!(rgb.contains(&"9999.000000.png".to_string()));
    assert_eq!(names(&own.join("depth")).len(), 3);
    // --overwrite writes into the user's folder without deleting anything.
    let (code, stderr) = synth(&theirs, "2", &["--overwrite"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(theirs.join("rgb/1234.000000.png")).unwrap(),
        "another"
    );
    // Its first frame, 1.000000.png, was replaced by name, as --overwrite says.
    assert_eq!(
        names(&theirs.join("rgb")).len(),
        3,
        "{:?}",
        names(&theirs.join("rgb"))
    );
}

#[test]
fn the_output_journal_lists_claims_before_writing_and_refuses_files_in_the_way() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("f");
    let mut folder = OutputFolder::open(&out, None, "test", false).unwrap();
    let a = folder.claim("a/one.txt").unwrap();
    // Names from a user's files (a COLMAP model's image names) cannot
    // claim a path outside the folder.
    for outside in ["../escape.png", "/tmp/escape.png", "a/../../escape.png"] {
        let e = folder.claim(outside).unwrap_err().to_string();
        assert!(e.contains("not a path inside the output folder"), "{e}");
    }
    // Listed before the file exists: a kill now leaves it claimed.
    let journal = std::fs::read_to_string(out.join(JOURNAL)).unwrap();
    assert!(journal.contains("a/one.txt"), "{journal}");
    std::fs::write(&a, "1").unwrap();
    // A second process on the busy folder is refused.
    let busy = bin()
        .args([
            "synth", "--scene", "orbit", "--frames", "1", "--width", "8", "--height", "8",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&busy.stderr);
    assert!(
        stderr.contains("not empty") || stderr.contains("another"),
        "{stderr}"
    );
    folder.finish().unwrap();
    // The user's file where the next run would write is in the way.
    std::fs::write(out.join("b.txt"), "mine").unwrap();
    let mut folder = OutputFolder::open(&out, None, "test", false).unwrap();
    let e = folder.claim("b.txt").unwrap_err().to_string();
    assert!(e.contains("b.txt") && e.contains("--overwrite"), "{e}");
    // A journal line that climbs out of the folder is never followed.
    drop(folder);
    // A run that fails after caching a stage (nothing claimed) keeps its
    // journal, so the re-run takes the folder as its own; a folder it made
    // and left empty goes.
    let failed = tmp.path().join("failed");
    let folder = OutputFolder::open(&failed, None, "test", false).unwrap();
    std::fs::create_dir_all(failed.join("stages/tracks")).unwrap();
    std::fs::write(failed.join("stages/tracks/cached.npy"), "x").unwrap();
    drop(folder);
    OutputFolder::open(&failed, None, "test", false)
        .expect("the re-run of a failed run is refused its own folder")
        .finish()
        .unwrap();
    let empty = tmp.path().join("empty");
    drop(OutputFolder::open(&empty, None, "test", false).unwrap());
    assert!(!empty.exists(), "a folder made and left empty stays");
    let outside = tmp.path().join("outside.txt");
    std::fs::write(&outside, "keep").unwrap();
    std::fs::write(out.join(JOURNAL), "# test\n../outside.txt\n/etc/hostname\n").unwrap();
    let folder = OutputFolder::open(&out, None, "test", false).unwrap();
    assert!(folder.finish().unwrap().is_empty());
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep");
    assert_eq!(std::fs::read_to_string(out.join("b.txt")).unwrap(), "mine");
}

#[test]
fn a_killed_runs_half_written_temporaries_are_removed_and_nothing_else() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("f");
    let mut folder = OutputFolder::open(&out, None, "test", false).unwrap();
    for rel in ["a/one.txt", "v.mp4"] {
        std::fs::write(folder.claim(rel).unwrap(), "done").unwrap();
    }
    folder.finish().unwrap();
    // A process that has exited: what it left is a killed run's.
    let mut gone = Command::new("true").spawn().unwrap();
    let dead = gone.id();
    gone.wait().unwrap();
    let mine = std::process::id();
    let left = [
        ("a/one.txt.tmp{dead}", false),
        ("v.mp4.partial{dead}.mp4", false),
        (".splatting-tapir.cache.tmp{dead}", false),
        // Not temporaries of listed files, or a live process's: kept.
        ("a/one.txt.tmp{mine}", true),
        ("user.txt.tmp{dead}", true),
        ("a/one.txt.tmpx", true),
        ("a/two.txt.tmp{dead}", true),
    ];
    let name = |t: &str| {
        t.replace("{dead}", &dead.to_string())
            .replace("{mine}", &mine.to_string())
    };
    for (t, _) in left {
        std::fs::write(out.join(name(t)), "half").unwrap();
    }
    // A damaged stage journal naming files outside its folder: their
    // temporaries are not this command's (mutation: without the guard in
    // remove_dead_temporaries, both are deleted).
    let outside = [
        tmp.path().join(name("outside.txt.tmp{dead}")),
        tmp.path().join(name("abs.txt.tmp{dead}")),
    ];
    for p in &outside {
        std::fs::write(p, "a user's").unwrap();
    }
    std::fs::write(
        out.join("poses.cache"),
        format!(
            "key 0 {{}}\nwriting ../outside.txt\nwriting {}\n",
            tmp.path().join("abs.txt").display()
        ),
    )
    .unwrap();
    splatting_tapir::pipeline::cache::StageCache::open(&out, "poses", &serde_json::json!({}))
        .unwrap();
    let folder = OutputFolder::open(&out, None, "test", false).unwrap();
    for p in &outside {
        assert!(p.exists(), "{} was deleted", p.display());
    }
    for (t, kept) in left {
        assert_eq!(out.join(name(t)).exists(), kept, "{}", name(t));
    }
    assert_eq!(
        std::fs::read_to_string(out.join("a/one.txt")).unwrap(),
        "done"
    );
    drop(folder);
}

/// A room small enough for a few seconds of splat training per hundred steps.
fn small_room(dir: &Path, name: &str, frames: usize) -> PathBuf {
    crate::common::textured_room(&dir.join(name), frames, (64, 48), false).root
}

#[test]
fn splat_resume_refuses_another_scenes_checkpoint_and_a_step_past_the_end() {
    let tmp = tempfile::tempdir().unwrap();
    let a = small_room(tmp.path(), "a", 6);
    let b = small_room(tmp.path(), "b", 7);
    let out = tmp.path().join("out");
    let splat = |input: &Path, iterations: &str| {
        let o = bin()
            .arg("splat")
            .arg(input)
            .arg("--out")
            .arg(&out)
            .args([
                "--iterations",
                iterations,
                "--checkpoint-every",
                "10",
                "--resume",
            ])
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, stderr) = splat(&a, "20");
    assert_eq!(code, Some(0), "{stderr}");
    let (code, stderr) = splat(&b, "30");
    assert_eq!(code, Some(1), "{stderr}");
    for words in [
        "checkpoint.safetensors",
        "other views or with other options",
        "--resume",
    ] {
        assert!(stderr.contains(words), "'{words}' not in: {stderr}");
    }
    let (code, stderr) = splat(&a, "10");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("past the 10 steps") && stderr.contains("--iterations"),
        "{stderr}"
    );
    let (code, stderr) = splat(&a, "30");
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("resuming at step 20"), "{stderr}");
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["iterations"], 30);
}

#[test]
fn run_killed_while_training_splats_resumes_from_the_trainers_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let room = crate::common::textured_room(&tmp.path().join("room"), 10, (80, 60), false).root;
    let out = tmp.path().join("out");
    let command = || {
        let mut c = bin();
        c.arg("run")
            .arg(&room)
            .arg("--out")
            .arg(&out)
            .args([
                "--points",
                "300",
                "--iterations",
                "60",
                "--checkpoint-every",
                "10",
            ])
            .arg("--no-video");
        c
    };
    let checkpoint = out.join("stages/splats/checkpoint.safetensors");
    let mut child = command()
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !checkpoint.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before its first checkpoint"
        );
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "no checkpoint"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // Some way past the first checkpoint, then a real kill.
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap();
    child.wait().unwrap();
    let o = command().output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let step: usize = stderr
        .split("splats: resuming at step ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("did not resume from the checkpoint: {stderr}"));
    assert!(
        (10..60).contains(&step) && step % 10 == 0,
        "resumed at {step}"
    );
    assert!(out.join("splats.ply").exists());
    // The splats are cached; the checkpoint has done its work.
    assert!(!checkpoint.exists());
}

/// The splats' training size: frames with a longer side past 1600 px are
/// downscaled by the smallest whole factor that brings them under, as
/// INRIA's 3DGS caps its inputs; `--splat-downscale` overrides it.
#[test]
fn splats_train_at_most_1600_pixels_wide_unless_told() {
    let auto = SplatOptions::default();
    assert_eq!(auto.factor((1296, 720)), 1);
    assert_eq!(auto.factor((1600, 900)), 1);
    assert_eq!(auto.factor((1920, 1080)), 2);
    assert_eq!(auto.factor((1080, 1920)), 2);
    assert_eq!(auto.factor((3840, 2160)), 3);
    let told = SplatOptions {
        downscale: Some(4),
        ..SplatOptions::default()
    };
    assert_eq!(told.factor((320, 240)), 4);
}
