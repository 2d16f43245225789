//! Crash and resume (issue 17): each long subcommand is killed with SIGKILL
//! several times over (during start-up, the moment a temporary appears, and
//! a seeded few milliseconds after a newly finished output); after every
//! kill each file under an output name is complete (equal to the
//! uninterrupted run's, or for report.json valid JSON), and the final re-run
//! gives outputs equal to an uninterrupted run, with no temporary of a cut
//! write left. For `splat`, whose backward pass adds float gradients
//! atomically so that two uninterrupted runs differ in the last bits, every
//! file must instead be complete in its format after each kill and after
//! resuming from its checkpoints.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use image::RgbImage;
use splatting_tapir::gpu::synthetic;
use splatting_tapir::seeded::unit_f32;

/// Files (relative path → bytes) under `dir`, temporaries of atomic writes
/// included: what a user would see there.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    names(dir)
        .into_iter()
        .filter_map(|rel| std::fs::read(dir.join(&rel)).ok().map(|b| (rel, b)))
        .collect()
}

/// Relative paths under `dir`, names only (cheap enough to poll).
fn names(dir: &Path) -> Vec<String> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_string_lossy().into_owned());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out
}

/// A half-written file: the temporary of an atomic write (`.tmp<pid>`) or
/// of the video writer (`.partial<pid>.mp4`).
fn temporary(name: &str) -> bool {
    name.contains(".tmp") || name.contains(".partial")
}

/// What a resumed run's outputs must be.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Same {
    /// Byte-equal to the uninterrupted run's.
    Bytes,
    /// Complete files of their format: for `splat`, whose float atomics
    /// make two uninterrupted runs differ in the last bits.
    Complete,
}

/// Whether `bytes` are a whole file of the format `name` says.
fn complete(name: &str, bytes: &[u8]) -> bool {
    let path = Path::new(name);
    match path.extension().and_then(|e| e.to_str()) {
        Some("ply") => splatting_tapir::splat::ply::decode_ply(bytes, path).is_ok(),
        Some("png") => image::load_from_memory(bytes).is_ok(),
        Some("json") => serde_json::from_slice::<serde_json::Value>(bytes).is_ok(),
        Some("safetensors") => safetensors::SafeTensors::deserialize(bytes).is_ok(),
        _ => !bytes.is_empty(),
    }
}

/// Outputs that legitimately differ between two complete runs (timings).
fn volatile(name: &str) -> bool {
    name.ends_with("report.json")
}

/// Runs `command` to completion in `out`, then kills fresh copies of it
/// `kills` times (each resuming what the kills before left: the first
/// during start-up, the others just after an output is finished), then
/// completes it; checks what every kill left and
/// the final outputs.
fn kill_and_resume(
    what: &str,
    command: &dyn Fn(&Path) -> Command,
    dir: &Path,
    kills: u64,
    same: Same,
) -> Kills {
    let reference_dir = dir.join(format!("{what}_reference"));
    let t = Instant::now();
    let o = command(&reference_dir).output().unwrap();
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let full = t.elapsed();
    let reference = files(&reference_dir);
    let out = dir.join(format!("{what}_killed"));
    let (mut landed, mut finished_seen, mut cut) = (0, 0, 0);
    for k in 0..kills {
        // The first kill lands during start-up (adapter, pipelines,
        // weights), or at the first finished output if that comes sooner;
        // the second and fourth the moment a temporary appears, to cut a
        // write; the others a seeded 0-8 ms after a new finished output
        // appears, so they hit the work on the next one, however fast this
        // machine runs.
        let finished = |dir: &Path| {
            names(dir)
                .iter()
                .filter(|n| reference.contains_key(*n) && !n.ends_with(".cache") && !volatile(n))
                .count()
        };
        let before = finished(&out);
        let jitter = Duration::from_micros((8000.0 * unit_f32(17 + k, 0)) as u64);
        let mut child = command(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let started = Instant::now();
        let mut at = Duration::ZERO;
        loop {
            if child.try_wait().unwrap().is_some() {
                break; // finished before the kill
            }
            let aim_at_a_write = k == 1 || k == 3;
            let due = if aim_at_a_write {
                names(&out).iter().any(|n| temporary(n))
            } else {
                finished(&out) > before || (k == 0 && started.elapsed() >= full.mul_f64(0.3))
            };
            if due {
                if !aim_at_a_write {
                    std::thread::sleep(jitter);
                }
                if child.try_wait().unwrap().is_none() {
                    at = started.elapsed();
                    child.kill().unwrap(); // SIGKILL on Unix
                    landed += 1;
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        child.wait().unwrap();
        let left = files(&out);
        cut += left.keys().any(|n| temporary(n)) as usize;
        for (name, bytes) in left {
            if name.ends_with(".cache") {
                // The stage journal is appended to; a torn last line is
                // ignored when read (tests/pipeline/cache.rs).
                continue;
            } else if volatile(&name) {
                let v: Result<serde_json::Value, _> = serde_json::from_slice(&bytes);
                assert!(v.is_ok(), "{what}: kill {k} at {at:?} left a torn {name}");
            } else if let Some(want) = reference.get(&name) {
                finished_seen += 1;
                if same == Same::Complete {
                    assert!(
                        complete(&name, &bytes),
                        "{what}: kill {k} at {at:?} left {name} torn ({} bytes)",
                        bytes.len()
                    );
                    continue;
                }
                assert!(
                    &bytes == want,
                    "{what}: kill {k} at {at:?} left {name} partial or different ({} of {} bytes)",
                    bytes.len(),
                    want.len()
                );
            }
        }
    }
    let o = command(&out).output().unwrap();
    assert!(
        o.status.success(),
        "{what} after the kills: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let got = files(&out);
    // What the kills cut off is cleared away when the folder is reopened.
    let stray: Vec<&String> = got.keys().filter(|n| temporary(n)).collect();
    assert!(
        stray.is_empty(),
        "{what}: temporaries left after resuming: {stray:?}"
    );
    for (name, want) in &reference {
        if volatile(name) || name.ends_with(".cache") {
            continue;
        }
        match same {
            Same::Bytes => assert_eq!(got.get(name), Some(want), "{what}: {name} after resuming"),
            Same::Complete => {
                let bytes = got
                    .get(name)
                    .unwrap_or_else(|| panic!("{what}: no {name} after resuming"));
                assert!(complete(name, bytes), "{what}: {name} torn after resuming");
            }
        }
    }
    if same == Same::Complete {
        // It continued from a checkpoint a killed run left, not from scratch.
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(
            log.contains("resuming at step"),
            "{what} did not resume: {log}"
        );
    }
    // Not vacuous: some kills came after outputs were finished, so the
    // check above compared real files and the re-runs resumed from them.
    assert!(
        finished_seen > 0,
        "{what}: no kill left a finished output to check"
    );
    eprintln!(
        "{what}: {landed} of {kills} kills landed in a {full:?} run, {cut} of them cut a write, \
         {finished_seen} finished outputs seen after them, all complete; outputs after resuming {}",
        if same == Same::Bytes {
            "equal"
        } else {
            "complete"
        }
    );
    // Most kills came before the end, for every command.
    assert!(
        landed >= 3,
        "{what}: only {landed} of {kills} kills landed before completion"
    );
    Kills { landed, cut }
}

/// What [`kill_and_resume`]'s kills did.
struct Kills {
    /// Came before the command finished.
    landed: usize,
    /// Left a half-written temporary behind.
    cut: usize,
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

#[test]
fn killed_depth_track_and_run_resume_to_the_same_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // depth: a seeded tiny checkpoint over 24 frames.
    let name = "tiny_v2_metric_56x84";
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/depth");
    let list: Vec<(String, Vec<usize>)> = serde_json::from_str(
        &std::fs::read_to_string(fixtures.join(format!("{name}.tensors.json"))).unwrap(),
    )
    .unwrap();
    let weights = dir.join("model.safetensors");
    synthetic::write_checkpoint(&weights, &list, 7).unwrap();
    std::fs::copy(
        fixtures.join(format!("{name}.config.json")),
        dir.join("config.json"),
    )
    .unwrap();
    let frames = dir.join("frames");
    std::fs::create_dir(&frames).unwrap();
    for i in 0..24u32 {
        RgbImage::from_fn(60, 45, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 5) as u8, (30 * i) as u8])
        })
        .save(frames.join(format!("f{i}.png")))
        .unwrap();
    }
    let depth = |out: &Path| {
        let mut c = bin();
        c.args(["depth", "--weights"])
            .arg(&weights)
            .args(["--size", "56"])
            .arg(&frames)
            .arg("--out")
            .arg(out);
        c
    };
    // track and run: a synthetic room.
    let room = crate::common::textured_room(&dir.join("room"), 12, (160, 120), false).root;
    let rgb: PathBuf = room.join("rgb");
    let track = |out: &Path| {
        let mut c = bin();
        c.args(["track", "--method", "klt", "--corners", "300"])
            .arg("--out")
            .arg(out)
            .arg(&rgb);
        c
    };
    let run = |out: &Path| {
        let mut c = bin();
        c.arg("run")
            .arg(&room)
            .arg("--out")
            .arg(out)
            .args(["--until", "poses", "--points", "300"]);
        c
    };
    let mut kills = vec![
        kill_and_resume("depth", &depth, dir, 5, Same::Bytes),
        kill_and_resume("track", &track, dir, 5, Same::Bytes),
        kill_and_resume("run", &run, dir, 5, Same::Bytes),
    ];
    // splat: resumed from its checkpoints (--resume), every 20 steps.
    let small = crate::common::textured_room(&dir.join("small_room"), 8, (64, 48), false).root;
    let splat = |out: &Path| {
        let mut c = bin();
        c.arg("splat").arg(&small).arg("--out").arg(out);
        c.args(["--iterations", "80", "--checkpoint-every", "20", "--resume"]);
        c
    };
    kills.push(kill_and_resume("splat", &splat, dir, 5, Same::Complete));
    // The harness is not vacuous: most kills came before the end, and some
    // cut a write half-way (whose temporary the resumed run cleared).
    let landed: usize = kills.iter().map(|k| k.landed).sum();
    let cut: usize = kills.iter().map(|k| k.cut).sum();
    assert!(
        landed >= 14,
        "only {landed} of 20 kills landed before completion"
    );
    assert!(
        cut >= 1,
        "no kill cut a write: the temporaries went untested"
    );
}
