//! TAPIR and BootsTAPIR on 50 frames at 256x256, the tracking stage's real cost.
//!
//! `cargo bench --bench track` builds each full network from the seeded
//! synthetic checkpoint (official names and shapes; timing does not depend on
//! the values), one [`Tracker`] for the shape, and times on it: a first call
//! with 64 points (pipelines compiled, buffers allocated), the same call
//! again (steady state), then 1,024 points (`TRACK_POINTS` to change), each
//! ended by a full GPU sync, with the phases (grids, cost volume,
//! refinement). `TRACK_VARIANTS=tapir` runs one network;
//! `BENCH_PROFILE_KERNELS=1` adds one more 64-point call per network with
//! every dispatch timed alone (per-kernel table). The PyTorch-CPU peer
//! is `tools/bench_tapir_torch.py` (tapnet's torch model on the same machine).

use std::time::Instant;

use image::RgbImage;
use splatting_tapir::geometry::ImageSize;
use splatting_tapir::gpu::{synthetic, ContextOptions, GpuContext, KernelTime, Weights};
use splatting_tapir::track::PointTracker;
use splatting_tapir::track::{
    Clip, QuerySpec, Tapir, TapirConfig, TapirVariant, Temporal, TrackOptions, Tracker,
};

const FRAMES: usize = 50;
const SIZE: usize = 256;

fn main() {
    env_logger::init();
    let ctx = GpuContext::new(&ContextOptions::default()).expect("a GPU adapter");
    println!("{}\n", ctx.describe());
    let points: usize =
        std::env::var("TRACK_POINTS").map_or(1024, |v| v.parse().expect("TRACK_POINTS"));
    let variants = std::env::var("TRACK_VARIANTS").unwrap_or_else(|_| "tapir,bootstapir".into());
    let frames: Vec<RgbImage> = (0..FRAMES)
        .map(|f| {
            let v = synthetic::uniform(&format!("frame{f}"), 1, SIZE * SIZE * 3);
            RgbImage::from_raw(
                SIZE as u32,
                SIZE as u32,
                v.iter().map(|x| ((x + 1.0) * 127.5) as u8).collect(),
            )
            .expect("frame")
        })
        .collect();
    let clip = Clip::new(frames).expect("clip");
    let dir = tempfile::tempdir().expect("temp dir");
    println!("| model | call | points | total s | grids s | cost volume s | refinement s |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    let profile_kernels = std::env::var_os("BENCH_PROFILE_KERNELS").is_some();
    let mut profiles = Vec::new();
    for name in variants.split(',') {
        let variant = match name {
            "tapir" => TapirVariant::Tapir,
            "bootstapir" => TapirVariant::BootsTapir,
            other => panic!("unknown variant {other}"),
        };
        let config = TapirConfig::new(variant, Temporal::Offline);
        let path = dir.path().join(format!("{name}.safetensors"));
        synthetic::write_checkpoint(&path, &config.tensors(), 1).expect("checkpoint");
        let model =
            Tapir::from_weights(&ctx, &Weights::open(&path).expect("open"), config).expect("load");
        let options = TrackOptions {
            profile: true,
            ..TrackOptions::default()
        };
        let tracker = Tracker::new(&ctx, &model, FRAMES, ImageSize::new(SIZE, SIZE), options)
            .expect("tracker");
        for (call, n) in [("first", 64), ("steady", 64), ("steady", points)] {
            let queries = QuerySpec::Uniform { count: n, seed: 7 }
                .generate(FRAMES, ImageSize::new(SIZE, SIZE));
            let t = Instant::now();
            let tracks = tracker.track(&ctx, &clip, &queries).expect("track");
            ctx.sync().expect("sync");
            let total = t.elapsed().as_secs_f64();
            assert_eq!(tracks.points, n);
            let p = tracker.timings();
            println!(
                "| {name} | {call} | {n} | {total:.1} | {:.1} | {:.1} | {:.1} |",
                p.grids, p.cost_volume, p.refinement
            );
        }
        if profile_kernels {
            let queries = QuerySpec::Uniform { count: 64, seed: 7 }
                .generate(FRAMES, ImageSize::new(SIZE, SIZE));
            ctx.set_kernel_profiling(true);
            tracker.track(&ctx, &clip, &queries).expect("track");
            profiles.push((name, KernelTime::table(&ctx.kernel_profile())));
            ctx.set_kernel_profiling(false);
        }
    }
    for (name, table) in profiles {
        println!(
            "\nKernels of one {name} call with 64 points, each dispatch timed alone:\n\n{table}"
        );
    }
}
