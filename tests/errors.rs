//! The bad-input table (issue 17, RELIABILITY.md): every user-facing error
//! through the binary, each with the words it must contain (what is wrong,
//! which file, tensor or option, what to do) and exit code 1: an error,
//! never a panic (101) or a silent success.

use std::path::Path;
use std::process::Command;

use image::{Luma, RgbImage};
use splatting_tapir::gpu::synthetic;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("RUST_BACKTRACE");
    c
}

fn fixture(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(p)
}

fn room(dir: &Path, name: &str) -> std::path::PathBuf {
    crate::common::textured_room(&dir.join(name), 8, (96, 72), false).root
}

fn frames(dir: &Path, name: &str, black: bool) -> std::path::PathBuf {
    let d = dir.join(name);
    std::fs::create_dir_all(&d).unwrap();
    for i in 0..3u32 {
        RgbImage::from_fn(64, 48, |x, y| {
            let v = if black {
                0
            } else {
                ((x * 7 + y * 13 + i * 5) % 256) as u8
            };
            image::Rgb([v, v / 2, 255 - v])
        })
        .save(d.join(format!("f{i}.png")))
        .unwrap();
    }
    d
}

#[test]
fn every_bad_input_gets_a_clear_error_and_exit_code_1() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let name = "tiny_v2_metric_56x84";
    let list: Vec<(String, Vec<usize>)> = serde_json::from_str(
        &std::fs::read_to_string(fixture(&format!("depth/{name}.tensors.json"))).unwrap(),
    )
    .unwrap();
    let config = fixture(&format!("depth/{name}.config.json"));
    let weights = dir.join("model.safetensors");
    synthetic::write_checkpoint(&weights, &list, 3).unwrap();
    let bytes = std::fs::read(&weights).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // A wrong shape: the first tensor with one row less.
    let mut wrong = list.clone();
    wrong[0].1[0] -= 1;
    let misshapen = dir.join("misshapen.safetensors");
    synthetic::write_checkpoint(&misshapen, &wrong, 3).unwrap();
    // NaN: every value of the checkpoint's first tensor.
    let nan = dir.join("nan.safetensors");
    {
        let w = splatting_tapir::gpu::Weights::open(&weights).unwrap();
        let mut tensors = std::collections::BTreeMap::new();
        let data: Vec<Vec<u8>> = list
            .iter()
            .enumerate()
            .map(|(i, (n, s))| {
                let v = w.host(n, s).unwrap();
                v.iter()
                    .flat_map(|x| if i == 0 { f32::NAN } else { *x }.to_le_bytes())
                    .collect()
            })
            .collect();
        for ((n, s), d) in list.iter().zip(&data) {
            tensors.insert(
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d)
                    .unwrap(),
            );
        }
        std::fs::write(&nan, safetensors::serialize(&tensors, None).unwrap()).unwrap();
    }
    let good = frames(dir, "frames", false);
    let black = frames(dir, "black", true);
    let junk = frames(dir, "junk", false);
    std::fs::write(junk.join("f1.png"), b"not a png").unwrap();
    let video = dir.join("clip.mp4");
    std::fs::write(&video, b"not really a video").unwrap();
    let lonely_room = room(dir, "lonely_room");
    // Every frame after the first blank: no track reaches a second frame.
    let mut rgb: Vec<_> = std::fs::read_dir(lonely_room.join("rgb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    rgb.sort();
    for p in &rgb[1..] {
        RgbImage::new(96, 72).save(p).unwrap();
    }
    let holes = room(dir, "holes");
    for e in std::fs::read_dir(holes.join("depth")).unwrap() {
        image::ImageBuffer::<Luma<u16>, Vec<u16>>::new(96, 72)
            .save(e.unwrap().path())
            .unwrap();
    }
    let offimage = dir.join("q.npy");
    std::fs::write(
        &offimage,
        splatting_tapir::npy::encode_f32(&[1, 3], &[0.0, 10.0, 99.0]),
    )
    .unwrap();
    let out = |n: &str| dir.join("out").join(n);
    let depth = |w: &Path, input: &Path, o: &Path| {
        let mut c = bin();
        c.arg("depth")
            .arg("--weights")
            .arg(w)
            .arg("--config")
            .arg(&config);
        c.args(["--size", "56"]).arg(input).arg("--out").arg(o);
        c
    };
    struct Row {
        what: &'static str,
        command: Command,
        says: Vec<String>,
    }
    let row = |what, command, says: &[&str]| Row {
        what,
        command,
        says: says.iter().map(|s| s.to_string()).collect(),
    };
    let mut rows = vec![
        row(
            "missing weights file",
            depth(&dir.join("absent.safetensors"), &good, &out("a")),
            &["absent.safetensors", "No such file"],
        ),
        row(
            "truncated weights",
            depth(&cut, &good, &out("b")),
            &["cut.safetensors", "truncated"],
        ),
        row(
            "weights of another model",
            depth(&misshapen, &good, &out("c")),
            &["misshapen.safetensors", &list[0].0, "expected"],
        ),
        row(
            "weights holding NaN",
            depth(&nan, &good, &out("d")),
            &["nan.safetensors", "non-finite", "weights/README.md"],
        ),
        row(
            "unreadable frame",
            depth(&weights, &junk, &out("e")),
            &["f1.png"],
        ),
        row(
            "output folder overlapping the input",
            depth(&weights, &good, &good),
            &["overlaps the input", "outside it"],
        ),
        row(
            "output location is a file",
            depth(&weights, &good, &video),
            &["clip.mp4", "is a file"],
        ),
    ];
    let mut ffmpeg = depth(&weights, &video, &out("f"));
    ffmpeg.env("PATH", dir.join("no-tools"));
    rows.push(row("missing ffmpeg", ffmpeg, &["ffmpeg", "install"]));
    let mut no_gpu = bin();
    no_gpu
        .arg("info")
        .env("VK_ICD_FILENAMES", dir.join("none.json"))
        .env("WGPU_BACKEND", "vulkan");
    rows.push(row(
        "no GPU adapter",
        no_gpu,
        &["no GPU adapter", "mesa-vulkan-drivers"],
    ));
    let (host, _) = crate::splat::project::random_scene(50, 1);
    splatting_tapir::splat::ply::write_ply(&dir.join("splats.ply"), &host).unwrap();
    std::fs::write(dir.join("one.tum"), "0 0 0 0 0 0 0 1\n").unwrap();
    let mut big = bin();
    big.arg("render")
        .arg(dir.join("splats.ply"))
        .arg("--cameras")
        .arg(dir.join("one.tum"));
    big.args([
        "--intrinsics",
        "20000,20000,20000,15000",
        "--size",
        "8000x6000",
    ]);
    big.arg("--out").arg(out("g"));
    rows.push(row(
        "buffer over the binding limit",
        big,
        &[
            "8000x6000",
            "storage binding",
            "max_storage_buffer_binding_size",
            "smaller image",
        ],
    ));
    let mut corners = bin();
    corners
        .args(["track", "--method", "klt", "--corners", "50"])
        .arg("--out")
        .arg(out("h"))
        .arg(&black);
    rows.push(row(
        "no texture to track",
        corners,
        &["no Shi-Tomasi corner", "--num-points"],
    ));
    let mut q = bin();
    q.args(["track", "--method", "klt", "--queries"])
        .arg(&offimage)
        .arg("--out")
        .arg(out("i"))
        .arg(&good);
    rows.push(row(
        "query off the image",
        q,
        &["q.npy", "row 0", "outside the 64x48 image"],
    ));
    let run = |input: &Path, o: &str| {
        let mut c = bin();
        c.arg("run")
            .arg(input)
            .arg("--out")
            .arg(out(o))
            .args(["--until", "poses", "--points", "200"]);
        c
    };
    rows.push(row(
        "no two frames share tracks",
        run(&lonely_room, "j"),
        &["poses", "no two frames share", "--points"],
    ));
    let mut c = run(&good, "m");
    c.arg("--tracker").arg("tapir");
    rows.push(row(
        "learned tracker without weights",
        c,
        &["--tracker tapir", "--track-weights", "weights/README.md"],
    ));
    let mut c = run(&good, "n");
    c.arg("--track-weights")
        .arg(dir.join("absent-tapir.safetensors"));
    rows.push(row(
        "tracker weights missing",
        c,
        &[
            "absent-tapir.safetensors",
            "no such file",
            "weights/README.md",
        ],
    ));
    let mut c = run(&good, "o");
    c.args(["--depth", "sensor"]);
    rows.push(row(
        "sensor depth asked of frames without one",
        c,
        &["--depth sensor", "has no depth maps", "--depth triangulate"],
    ));
    let mut c = run(&good, "p");
    c.args(["--intrinsics", "500,500,32"]);
    rows.push(row(
        "malformed intrinsics",
        c,
        &["--intrinsics", "3 values", "fx,fy,cx,cy"],
    ));
    let mut c = run(&good, "q");
    c.arg("--depth").arg(dir.join("no-such-depth"));
    rows.push(row(
        "depth folder missing",
        c,
        &["--depth", "no-such-depth", "folder of depth maps"],
    ));
    rows.push(row(
        "depth maps without valid depth",
        run(&holes, "k"),
        &["depth"],
    ));
    rows.push(row(
        "malformed dataset line",
        run(&fixture("tum/malformed_rgb_list"), "l"),
        &["rgb.txt:4:"],
    ));
    let mut ev = bin();
    ev.args(["eval", "--delta", "0", "--gt"])
        .arg(fixture("eval/gt.tum"))
        .arg("--est")
        .arg(fixture("eval/est.tum"));
    rows.push(row(
        "impossible option",
        ev,
        &["over 0 frames", "a delta from 1 to 59"],
    ));
    let mut view = bin();
    view.arg("view")
        .arg(dir.join("none.ply"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY");
    rows.push(row(
        "no display for the viewer",
        view,
        &["no display", "xvfb-run"],
    ));
    // A folder this process cannot write: read-only for a user, immutable
    // (chattr +i) for root, whom permissions do not stop.
    let locked = dir.join("locked");
    std::fs::create_dir(&locked).unwrap();
    let lock = |on: bool| {
        let root = Command::new("id")
            .arg("-u")
            .output()
            .is_ok_and(|o| o.stdout.starts_with(b"0"));
        let ok = if root {
            Command::new("chattr")
                .arg(if on { "+i" } else { "-i" })
                .arg(&locked)
                .status()
                .is_ok_and(|s| s.success())
        } else {
            use std::os::unix::fs::PermissionsExt;
            let mode = if on { 0o555 } else { 0o755 };
            std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(mode)).is_ok()
        };
        assert!(
            ok,
            "cannot make {} read-only (chattr needs e2fsprogs and an ext4/xfs disk)",
            locked.display()
        );
    };
    lock(true);
    rows.push(row(
        "read-only output folder",
        depth(&dir.join("absent.safetensors"), &good, &locked),
        &["locked", "not writable"],
    ));
    let mut failures = Vec::new();
    for mut r in rows {
        let o = r.command.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        let first = stderr
            .lines()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("")
            .to_string();
        eprintln!("| {} | {} |", r.what, stderr.trim().replace('\n', " "));
        let missing: Vec<&String> = r
            .says
            .iter()
            .filter(|s| !stderr.contains(s.as_str()))
            .collect();
        if o.status.code() != Some(1) || !missing.is_empty() {
            failures.push(format!(
                "{}: exit {:?}, missing {missing:?} in: {first}",
                r.what,
                o.status.code()
            ));
        }
    }
    lock(false);
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Options that cannot be right are refused when they are parsed (clap's
/// exit code 2), naming the option, instead of being clamped, reinterpreted,
/// or failing later with a message about something else (issue 27).
#[test]
fn impossible_options_are_refused_by_name_when_parsed() {
    let tmp = tempfile::tempdir().unwrap();
    let good = frames(tmp.path(), "frames", false);
    let out = tmp.path().join("out");
    let run = |extra: &[&str]| {
        let mut c = bin();
        c.arg("run").arg(&good).arg("--out").arg(&out).args(extra);
        c
    };
    let mut render = bin();
    render.args(["render", "x.ply", "--cameras", "t.txt", "--out"]);
    render.arg(&out);
    let mut rows: Vec<(&str, Command, &[&str])> = vec![
        ("--fps 0", run(&["--fps", "0"]), &["--fps", "above 0"]),
        (
            "--fps negative",
            run(&["--fps", "-30"]),
            &["--fps", "above 0"],
        ),
        ("--points 0", run(&["--points", "0"]), &["--points", "0"]),
        (
            "--noise-bound 0",
            run(&["--noise-bound", "0"]),
            &["--noise-bound", "above 0"],
        ),
        (
            "--noise-bound NaN",
            run(&["--noise-bound", "NaN"]),
            &["--noise-bound"],
        ),
        ("--chunk 1", run(&["--chunk", "1"]), &["--chunk", "1"]),
        (
            "--iterations 0",
            run(&["--iterations", "0"]),
            &["--iterations", "0"],
        ),
        (
            "--max-depth 0",
            run(&["--max-depth", "0"]),
            &["--max-depth"],
        ),
    ];
    render.args(["--size", "0x0"]);
    rows.push(("render --size 0x0", render, &["--size", "at least 1"]));
    let mut frames_arg = bin();
    frames_arg.args([
        "render",
        "x.ply",
        "--cameras",
        "t.txt",
        "--video-frames",
        "1",
        "--out",
    ]);
    frames_arg.arg(&out);
    rows.push((
        "render --video-frames 1",
        frames_arg,
        &["--video-frames", "1"],
    ));
    let mut failures = Vec::new();
    for (what, mut c, says) in rows {
        let o = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        let missing: Vec<&&str> = says.iter().filter(|s| !stderr.contains(**s)).collect();
        if o.status.code() != Some(2) || !missing.is_empty() {
            failures.push(format!(
                "{what}: exit {:?}, missing {missing:?} in {stderr}",
                o.status.code()
            ));
        }
    }
    // Checked against each other, after parsing: an error (exit 1) naming both.
    let o = run(&["--chunk", "10", "--chunk-overlap", "10"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.code() != Some(1) || !stderr.contains("--chunk-overlap 10 must be below --chunk 10")
    {
        failures.push(format!("--chunk-overlap >= --chunk: {stderr}"));
    }
    // A negative focal is a value, not a flag, and is refused as a focal.
    let o = run(&["--intrinsics", "-78.75,78.75,32,24"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.code() != Some(1) || !stderr.contains("--intrinsics -78.75") {
        failures.push(format!("negative focal: {stderr}"));
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(!out.exists(), "a refused command made its output folder");
}

/// ffmpeg stopping early is ffmpeg's error, never a SIGPIPE death; a video
/// folder that does not exist fails before any rendering; a closed stdout
/// ends only the printing (issue 27).
#[test]
fn a_stopped_ffmpeg_or_a_closed_stdout_is_reported_not_a_silent_death() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (host, _) = crate::splat::project::random_scene(50, 1);
    let ply = dir.join("splats.ply");
    splatting_tapir::splat::ply::write_ply(&ply, &host).unwrap();
    std::fs::write(dir.join("two.tum"), "0 0 0 0 0 0 0 1\n1 0.1 0 0 0 0 0 1\n").unwrap();
    let render = |out: &str, video: &Path| {
        let mut c = bin();
        c.arg("render")
            .arg(&ply)
            .arg("--cameras")
            .arg(dir.join("two.tum"));
        c.args([
            "--intrinsics",
            "40,40,32,24",
            "--size",
            "64x48",
            "--video-frames",
            "60",
        ]);
        c.arg("--out").arg(dir.join(out)).arg("--video").arg(video);
        c
    };
    // Into a folder that does not exist: refused before rendering.
    let o = render("a", &dir.join("no/such/folder/v.mp4"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no/such/folder") && stderr.contains("does not exist"),
        "{stderr}"
    );
    assert!(
        !dir.join("a").exists(),
        "made its output folder before refusing"
    );
    // An ffmpeg that stops reading at once (as one without libx264 does).
    let tools = dir.join("tools");
    std::fs::create_dir(&tools).unwrap();
    let fake = tools.join("ffmpeg");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho \"Unknown encoder 'libx264'\" >&2\nexit 1\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let video = dir.join("v.mp4");
    let mut c = render("b", &video);
    c.env("PATH", format!("{}:/usr/bin:/bin", tools.display()));
    let o = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "killed? {:?} {stderr}", o.status);
    assert!(stderr.contains("Unknown encoder 'libx264'"), "{stderr}");
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("v.mp4"))
        .collect();
    assert!(left.is_empty(), "a partial video was left: {left:?}");
    // A closed stdout: the command still writes every file. render prints
    // a line after the views and before the video.
    let mut c = render("c", &video);
    c.stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut child = c.spawn().unwrap();
    drop(child.stdout.take()); // the reader is gone, as after `| head -c0`
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "{:?} {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(video.is_file(), "the video after a closed stdout");
    assert_eq!(
        names_in(&dir.join("c")),
        vec!["frame_000000.png", "frame_000001.png"]
    );
}

fn names_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    v.sort();
    v
}

/// Issue 27 item 15: with RUST_BACKTRACE set (common on developer
/// machines) a user's error is its message, not a backtrace; without an
/// XDG_RUNTIME_DIR Mesa's complaint does not open every command's output;
/// an empty splat file renders the background with a warning; a focal
/// length below a pixel is refused as one.
#[test]
fn user_errors_read_as_errors_and_empty_inputs_are_said() {
    let tmp = tempfile::tempdir().unwrap();
    let mut ev = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"));
    ev.args(["eval", "--delta", "0", "--gt"])
        .arg(fixture("eval/gt.tum"))
        .arg("--est")
        .arg(fixture("eval/est.tum"))
        .env("RUST_BACKTRACE", "1")
        .env_remove("RUST_LIB_BACKTRACE")
        .env_remove("XDG_RUNTIME_DIR");
    let o = ev.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("over 0 frames"), "{stderr}");
    assert!(
        !stderr.contains("backtrace")
            && !stderr.contains("rust_begin_unwind")
            && stderr.lines().count() < 6,
        "a backtrace for a user's error: {stderr}"
    );
    // A GPU command without a runtime dir: no Mesa complaint.
    let o = Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
        .arg("info")
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
    // An empty PLY renders, with a warning.
    let empty = tmp.path().join("empty.ply");
    splatting_tapir::splat::ply::write_ply(&empty, &splatting_tapir::splat::HostSplats::default())
        .unwrap();
    std::fs::write(tmp.path().join("one.tum"), "0 0 0 0 0 0 0 1\n").unwrap();
    let o = bin()
        .arg("render")
        .arg(&empty)
        .arg("--cameras")
        .arg(tmp.path().join("one.tum"))
        .args(["--intrinsics", "40,40,32,24", "--size", "64x48", "--out"])
        .arg(tmp.path().join("views"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("holds no splats"), "{stderr}");
    // A focal length of 1e-30 is not read as a camera.
    let good = frames(tmp.path(), "frames", false);
    let o = bin()
        .arg("run")
        .arg(&good)
        .arg("--out")
        .arg(tmp.path().join("out"))
        .args(["--intrinsics", "1e-30,1e-30,32,24"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("--intrinsics") && stderr.contains("below one pixel"),
        "{stderr}"
    );
}
