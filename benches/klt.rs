//! KLT on `KLT_FRAMES` (default 50) frames at `KLT_SIZE` (default 640x480)
//! of the synthetic textured room with `KLT_POINTS` (default 5000)
//! Shi-Tomasi corners from frame 0, forward-backward check on: the corner
//! detection and the tracking timed apart, each ended by a GPU sync. The
//! peer, OpenCV's calcOpticalFlowPyrLK on the same frames and corners with
//! the same settings, is `tools/bench_klt_opencv.py` (run it in the same
//! session on the frames this bench leaves in `target/klt-bench/`).
//! `cargo bench --bench klt`.

use std::time::Instant;

use splatting_tapir::gpu::{ContextOptions, GpuContext, KernelTime};
use splatting_tapir::synth::{write_sequence, SceneKind, SynthOptions};
use splatting_tapir::track::klt::{corner_queries, CornerOptions, Klt};
use splatting_tapir::track::Clip;
use splatting_tapir::track::PointTracker;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let ctx = GpuContext::new(&ContextOptions::default()).expect("GPU context");
    println!("{}\n", ctx.describe());
    let frames = env("KLT_FRAMES", 50);
    let points = env("KLT_POINTS", 5000);
    let (w, h) = std::env::var("KLT_SIZE")
        .ok()
        .and_then(|s| {
            s.split_once('x')
                .and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        })
        .unwrap_or((640, 480));
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/klt-bench");
    let data = write_sequence(
        &dir,
        &SynthOptions {
            scene: SceneKind::TexturedRoom,
            frames,
            width: w,
            height: h,
            distortion: false,
            corrupt_depth: false,
        },
    )
    .expect("synthetic frames");
    let ds = splatting_tapir::datasets::TumDataset::open(&data.root).expect("dataset");
    let images: Vec<_> = (0..frames)
        .map(|i| ds.read_rgb(i).expect("frame"))
        .collect();
    let clip = Clip::new(images).expect("clip");
    let options = CornerOptions {
        max_corners: points,
        quality: 0.001,
        min_distance: 3.0,
    };
    let t = Instant::now();
    let queries = corner_queries(&ctx, &clip, &[0], points, &options).expect("corners");
    ctx.sync().expect("sync");
    let corners_s = t.elapsed().as_secs_f64();
    // The same corners for the OpenCV peer, OpenCV's pixel convention.
    let rows: Vec<f32> = queries
        .iter()
        .flat_map(|q| [q.x - 0.5, q.y - 0.5])
        .collect();
    splatting_tapir::npy::write_f32(&dir.join("corners.npy"), &[queries.len(), 2], &rows)
        .expect("corners.npy");
    let klt = Klt::default();
    let t = Instant::now();
    let tracks = klt.track(&ctx, &clip, &queries).expect("track");
    ctx.sync().expect("sync");
    let track_s = t.elapsed().as_secs_f64();
    let visible = tracks.visible();
    let alive = (0..tracks.points)
        .filter(|n| visible[n * frames + frames - 1])
        .count();
    println!("| frames | size | points | corners s | tracking s | per frame pair ms | alive at the end |");
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| {frames} | {w}x{h} | {} | {corners_s:.2} | {track_s:.1} | {:.0} | {alive} |",
        queries.len(),
        1e3 * track_s / (frames - 1) as f64
    );
    // Where the time goes: every dispatch of tracking the first frame pair,
    // run alone and timed.
    let pair = Clip::new(clip.frames()[..2].to_vec()).expect("clip");
    ctx.set_kernel_profiling(true);
    klt.track(&ctx, &pair, &queries).expect("profiled track");
    let times: Vec<KernelTime> = ctx.kernel_profile();
    ctx.set_kernel_profiling(false);
    println!(
        "\nper-kernel profile of the first frame pair:\n{}",
        KernelTime::table(&times)
    );
    println!(
        "\nframes and corners for tools/bench_klt_opencv.py: {}",
        dir.display()
    );
}
