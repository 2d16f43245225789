//! Frame sources: natural order, selection, resizing, errors naming the file,
//! and video decoding through ffmpeg/ffprobe (stand-in scripts when ffmpeg is
//! not installed, so the pipe protocol is always tested).

use std::path::Path;

use image::{Rgb, RgbImage};
use splatting_tapir::frames::{
    natural_cmp, FrameError, FrameOptions, FrameSource, Resize, VideoTools,
};

fn save(dir: &Path, name: &str, w: u32, h: u32, value: u8) {
    RgbImage::from_pixel(w, h, Rgb([value, 0, 0]))
        .save(dir.join(name))
        .unwrap();
}

fn folder_with(names: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (i, n) in names.iter().enumerate() {
        save(dir.path(), n, 8, 6, i as u8);
    }
    dir
}

#[test]
fn natural_order_and_extensions() {
    assert!(natural_cmp("frame_2.png", "frame_10.png").is_lt());
    assert!(natural_cmp("frame_010.png", "frame_9.png").is_gt());
    assert!(natural_cmp("A1.png", "a2.png").is_lt());
    let dir = folder_with(&["frame_10.png", "frame_2.JPG", "frame_1.jpeg", "frame_3.PNG"]);
    std::fs::write(dir.path().join("notes.txt"), "not a frame").unwrap();
    let src = FrameSource::folder(dir.path()).unwrap();
    let names: Vec<String> = src
        .frames(&FrameOptions::default())
        .unwrap()
        .map(|f| f.unwrap().id.stem)
        .collect();
    assert_eq!(names, ["frame_1", "frame_2", "frame_3", "frame_10"]);
}

#[test]
fn stride_range_max_and_resize() {
    let names: Vec<String> = (0..12).map(|i| format!("f{i}.png")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let dir = folder_with(&refs);
    let src = FrameSource::open(dir.path(), &VideoTools::default()).unwrap();
    assert_eq!(src.len(), 12);
    let take = |o: FrameOptions| -> Vec<usize> {
        src.frames(&o)
            .unwrap()
            .map(|f| f.unwrap().id.index)
            .collect()
    };
    let all = FrameOptions::default();
    assert_eq!(take(all.clone()), (0..12).collect::<Vec<_>>());
    let stride = FrameOptions {
        stride: 3,
        ..all.clone()
    };
    assert_eq!(take(stride), [0, 3, 6, 9]);
    let range = FrameOptions {
        stride: 2,
        start: 3,
        end: Some(10),
        ..all.clone()
    };
    assert_eq!(take(range), [3, 5, 7, 9]);
    let max = FrameOptions {
        start: 5,
        max_frames: Some(2),
        ..all.clone()
    };
    assert_eq!(take(max), [5, 6]);
    // Pixel values follow the index: the right file was decoded.
    let f = src.frames(&all).unwrap().nth(7).unwrap().unwrap();
    assert_eq!(f.image.get_pixel(0, 0)[0], 7);
    let sized = |r: Resize| {
        let o = FrameOptions {
            resize: Some(r),
            max_frames: Some(1),
            ..all.clone()
        };
        src.frames(&o)
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .image
            .dimensions()
    };
    assert_eq!(sized(Resize::MaxSide(4)), (4, 3));
    assert_eq!(sized(Resize::MaxSide(100)), (8, 6));
    assert_eq!(sized(Resize::Exact(5, 5)), (5, 5));
    let bad = FrameOptions {
        stride: 0,
        ..all.clone()
    };
    assert!(matches!(src.frames(&bad), Err(FrameError::Options(_))));
    let empty = FrameOptions { start: 20, ..all };
    assert!(matches!(
        src.frames(&empty),
        Err(FrameError::NoFrames { .. })
    ));
}

#[test]
fn corrupt_and_mismatched_frames_name_the_file() {
    let dir = folder_with(&["a_1.png", "a_2.png"]);
    std::fs::write(dir.path().join("a_3.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    save(dir.path(), "a_4.png", 9, 6, 0);
    let src = FrameSource::folder(dir.path()).unwrap();
    let results: Vec<_> = src.frames(&FrameOptions::default()).unwrap().collect();
    assert_eq!(results.len(), 3, "iteration stops after the first error");
    let e = results[2].as_ref().unwrap_err().to_string();
    assert!(e.contains("a_3.png") && e.contains("decode"), "{e}");

    let skip_corrupt = FrameOptions {
        stride: 3,
        ..FrameOptions::default()
    };
    let results: Vec<_> = src.frames(&skip_corrupt).unwrap().collect();
    let e = results[1].as_ref().unwrap_err().to_string();
    assert!(
        e.contains("a_4.png") && e.contains("(9, 6)") && e.contains("a_1.png"),
        "{e}"
    );
    let empty = tempfile::tempdir().unwrap();
    let e = FrameSource::folder(empty.path()).unwrap_err().to_string();
    assert!(e.contains("no frames"), "{e}");
}

#[test]
fn missing_ffmpeg_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    std::fs::write(&video, b"whatever").unwrap();
    let tools = VideoTools {
        ffmpeg: dir.path().join("no-ffmpeg"),
        ffprobe: dir.path().join("no-ffprobe"),
    };
    let e = FrameSource::open(&video, &tools).unwrap_err().to_string();
    assert!(
        e.contains("no-ffprobe")
            && e.contains("install ffmpeg")
            && e.contains("folder of frames")
            && e.contains("clip.mp4"),
        "{e}"
    );
}

#[cfg(unix)]
fn script(path: &Path, body: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// Stand-ins speaking ffprobe's key=value output and ffmpeg's rawvideo pipe.
#[cfg(unix)]
#[test]
fn video_frames_come_through_the_rawvideo_pipe() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h, n) = (4u32, 2u32, 5usize);
    let raw: Vec<u8> = (0..n)
        .flat_map(|f| (0..w * h).flat_map(move |p| [f as u8 * 10, p as u8, 7]))
        .collect();
    std::fs::write(dir.path().join("raw.bin"), &raw).unwrap();
    let tools = VideoTools {
        ffmpeg: dir.path().join("ffmpeg"),
        ffprobe: dir.path().join("ffprobe"),
    };
    script(
        &tools.ffprobe,
        "printf 'width=4\\nheight=2\\nr_frame_rate=30000/1001\\nnb_read_packets=5\\n'",
    );
    script(
        &tools.ffmpeg,
        &format!("cat '{}'", dir.path().join("raw.bin").display()),
    );
    let video = dir.path().join("clip.mp4");
    std::fs::write(&video, b"stand-in").unwrap();
    let src = FrameSource::open(&video, &tools).unwrap();
    let FrameSource::Video { info, .. } = &src else {
        panic!("a file opens as a video")
    };
    assert_eq!((info.width, info.height, info.frames), (4, 2, 5));
    assert!((info.fps - 29.97).abs() < 0.01);
    let o = FrameOptions {
        stride: 2,
        start: 1,
        ..FrameOptions::default()
    };
    let frames: Vec<_> = src.frames(&o).unwrap().map(Result::unwrap).collect();
    assert_eq!(
        frames.iter().map(|f| f.id.index).collect::<Vec<_>>(),
        [1, 3]
    );
    assert_eq!(frames[1].id.stem, "frame_000003");
    assert_eq!(frames[1].image.get_pixel(2, 1).0, [30, 6, 7]);

    // A stream shorter than ffprobe said is an error naming the video.
    script(&tools.ffmpeg, "head -c 30 /dev/zero");
    let r: Vec<_> = src.frames(&FrameOptions::default()).unwrap().collect();
    let e = r.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(
        e.contains("clip.mp4") && e.contains("damaged after frame 1 of the 5"),
        "{e}"
    );
}

/// The real executables (always under CI; elsewhere when installed).
#[test]
fn real_ffmpeg_decodes_a_generated_video() {
    let tools = VideoTools::default();
    let have = std::process::Command::new(&tools.ffmpeg)
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        // CI installs ffmpeg (.ci/run): there a missing decoder is a failure, not a skip.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have ffmpeg for the real-video test"
        );
        eprintln!(
            "ffmpeg not installed: real-video decoding not exercised (stand-ins cover the pipe)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("test.mp4");
    let status = std::process::Command::new(&tools.ffmpeg)
        .args([
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=64x48:rate=10:duration=1",
        ])
        .args(["-pix_fmt", "yuv420p"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(status.success());
    let src = FrameSource::open(&video, &tools).unwrap();
    assert_eq!(src.len(), 10);
    let frames: Vec<_> = src
        .frames(&FrameOptions {
            stride: 4,
            ..FrameOptions::default()
        })
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(
        frames.iter().map(|f| f.id.index).collect::<Vec<_>>(),
        [0, 4, 8]
    );
    assert_eq!(frames[0].image.dimensions(), (64, 48));
    // ffmpeg's own PNG export of the same video (frame_1 .. frame_10, so
    // natural order matters) must match the rawvideo pipe pixel for pixel.
    let pngs = dir.path().join("pngs");
    std::fs::create_dir(&pngs).unwrap();
    let status = std::process::Command::new(&tools.ffmpeg)
        .args(["-v", "error", "-i"])
        .arg(&video)
        .arg(pngs.join("frame_%d.png"))
        .status()
        .unwrap();
    assert!(status.success());
    let folder = FrameSource::folder(&pngs).unwrap();
    let all = FrameOptions::default();
    for (a, b) in src.frames(&all).unwrap().zip(folder.frames(&all).unwrap()) {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert_eq!(b.id.stem, format!("frame_{}", a.id.index + 1));
        assert!(
            a.image == b.image,
            "frame {} differs from {}",
            a.id.index,
            b.id.stem
        );
    }
    assert_ne!(
        frames[0].image, frames[1].image,
        "testsrc changes over time"
    );
}

/// ffmpeg on a generated clip: `args` after the lavfi input, written to `out`.
fn generate(out: &Path, source: &str, args: &[&str]) {
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i", source])
        .args(args)
        .arg(out)
        .status()
        .expect("ffmpeg (CI installs it)");
    assert!(status.success(), "ffmpeg writing {}", out.display());
}

/// Issue 28: a phone's portrait video is landscape pixels with a rotation
/// tag; ffmpeg decodes it rotated, so the frames must be read at the
/// rotated size (they were mis-strided before), and each frame must equal
/// the plain video's frame turned a quarter.
#[test]
fn a_rotated_video_is_read_upright_at_its_displayed_size() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.mp4");
    // Lossless, so the rotated frames can be compared exactly.
    generate(
        &plain,
        "testsrc=size=64x48:rate=10:duration=0.5",
        &["-c:v", "libx264rgb", "-qp", "0"],
    );
    let rotated = dir.path().join("rotated.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&plain)
        .args(["-c", "copy", "-metadata:s:v:0", "rotate=90"])
        .arg(&rotated)
        .status()
        .unwrap();
    assert!(status.success());
    let tools = VideoTools::default();
    let src = FrameSource::open(&rotated, &tools).unwrap();
    let FrameSource::Video { info, .. } = &src else {
        panic!("not a video")
    };
    assert_eq!(
        (info.width, info.height),
        (48, 64),
        "rotation {}",
        info.rotation
    );
    assert_eq!(info.rotation.rem_euclid(180), 90);
    let first = |s: &FrameSource| {
        s.frames(&FrameOptions::default())
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .image
    };
    let upright = first(&src);
    let flat = first(&FrameSource::open(&plain, &tools).unwrap());
    assert_eq!(upright.dimensions(), (48, 64));
    let turned = if info.rotation.rem_euclid(360) == 90 {
        image::imageops::rotate270(&flat)
    } else {
        image::imageops::rotate90(&flat)
    };
    assert_eq!(
        upright, turned,
        "the decoded frame is not the plain frame turned"
    );
}

/// Issue 27: a video damaged part way says where, and `truncated_ok` uses
/// the frames before the damage.
#[test]
fn a_truncated_video_says_where_and_gives_its_decodable_frames_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole.mp4");
    generate(
        &whole,
        "testsrc=size=64x48:rate=10",
        &[
            "-frames:v",
            "20",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-g",
            "5",
        ],
    );
    // The index first (faststart), so the container still lists every
    // packet after the cut.
    let fast = dir.path().join("fast.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&whole)
        .args(["-c", "copy", "-movflags", "+faststart"])
        .arg(&fast)
        .status()
        .unwrap();
    assert!(status.success());
    let bytes = std::fs::read(&fast).unwrap();
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 4 / 5]).unwrap();
    let src = FrameSource::open(&cut, &VideoTools::default()).unwrap();
    let all: Vec<_> = src.frames(&FrameOptions::default()).unwrap().collect();
    let err = all
        .iter()
        .find_map(|f| f.as_ref().err())
        .unwrap_or_else(|| panic!("{} frames and no error", all.len()));
    let FrameError::Truncated {
        decoded, listed, ..
    } = err
    else {
        panic!("{err}")
    };
    assert!(*decoded > 0 && decoded < listed, "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("cut.mp4") && msg.contains("--truncated-ok"),
        "{msg}"
    );
    let kept: Vec<_> = src
        .frames(&FrameOptions {
            truncated_ok: true,
            ..FrameOptions::default()
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(kept.len(), *decoded);
}

/// A JPEG with an EXIF orientation (as phones write portrait photos) is
/// read turned upright.
#[test]
fn exif_orientation_turns_a_jpeg_upright() {
    let dir = tempfile::tempdir().unwrap();
    // A left half dark, a right half bright: a quarter turn puts them on top
    // and bottom.
    let img = RgbImage::from_fn(32, 16, |x, _| {
        if x < 16 {
            Rgb([20, 20, 20])
        } else {
            Rgb([230, 230, 230])
        }
    });
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
        .encode_image(&img)
        .unwrap();
    // An APP1 Exif segment right after SOI: big-endian TIFF, one IFD entry,
    // Orientation (0x0112) = 6 (rotate 90° clockwise to view).
    let tiff: Vec<u8> = [
        &b"MM\x00\x2a\x00\x00\x00\x08"[..],
        &[0x00, 0x01],
        &[
            0x01, 0x12, 0x00, 0x03, 0x00, 0x00, 0x00, 0x01, 0x00, 0x06, 0x00, 0x00,
        ],
        &[0x00, 0x00, 0x00, 0x00],
    ]
    .concat();
    let mut app1 = b"Exif\x00\x00".to_vec();
    app1.extend_from_slice(&tiff);
    let len = (app1.len() + 2) as u16;
    let mut file = vec![0xFF, 0xD8, 0xFF, 0xE1];
    file.extend_from_slice(&len.to_be_bytes());
    file.extend_from_slice(&app1);
    file.extend_from_slice(&jpeg[2..]);
    let path = dir.path().join("portrait.jpg");
    std::fs::write(&path, &file).unwrap();
    let upright = splatting_tapir::frames::decode_upright(&path).unwrap();
    assert_eq!(upright.dimensions(), (16, 32));
    // Turned clockwise: the left (dark) half is now on top.
    assert!(
        upright.get_pixel(8, 4)[0] < 60,
        "{:?}",
        upright.get_pixel(8, 4)
    );
    assert!(
        upright.get_pixel(8, 28)[0] > 180,
        "{:?}",
        upright.get_pixel(8, 28)
    );
    // A folder of such frames is read upright too.
    let src = FrameSource::open(dir.path(), &VideoTools::default()).unwrap();
    let f = src
        .frames(&FrameOptions::default())
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    assert_eq!(f.image.dimensions(), (16, 32));
}
