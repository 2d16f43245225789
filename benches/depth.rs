//! Depth-Anything-V2-Small per frame, the depth stage's real cost.
//!
//! `cargo bench --bench depth` builds the full 24.8 M-parameter model from the
//! seeded synthetic checkpoint (official names and shapes; timing does not
//! depend on the values), then times one 518x518 and one 518x686 forward pass:
//! the first call (pipelines compiled, position embeddings interpolated) and
//! the median of the next `REPS`, each ended by a full GPU sync. Per-stage
//! times: `RUST_LOG=splatting_tapir::depth=debug`; per-kernel times of one
//! more 518x518 frame: `BENCH_PROFILE_KERNELS=1`. The PyTorch-CPU peer is
//! `tools/bench_depth_torch.py` (transformers on the same machine).

use std::time::Instant;

use splatting_tapir::depth::{DepthConfig, DepthKind, DepthModel, EncoderSize, Naming, Version};
use splatting_tapir::gpu::{synthetic, ContextOptions, GpuContext, KernelTime, Tensor, Weights};

const REPS: usize = 3;

fn main() {
    env_logger::init();
    let ctx = GpuContext::new(&ContextOptions::default()).expect("a GPU adapter");
    println!("{}\n", ctx.describe());
    let config = DepthConfig::preset(EncoderSize::Small, Version::V2, DepthKind::Relative);
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("v2-small.safetensors");
    synthetic::write_checkpoint(&path, &config.tensors(Naming::HuggingFace, 1370), 1)
        .expect("checkpoint");
    let t = Instant::now();
    let weights = Weights::open(&path).expect("open");
    let model = DepthModel::load(&ctx, &weights, config, None).expect("load");
    ctx.sync().expect("sync");
    println!("load + upload: {:.2} s\n", t.elapsed().as_secs_f64());
    println!("| model | input | first call s | steady s/frame |");
    println!("|---|---|---:|---:|");
    let profile_kernels = std::env::var_os("BENCH_PROFILE_KERNELS").is_some();
    let mut profiles = Vec::new();
    for (h, w) in [(518, 518), (518, 686)] {
        let data: Vec<f32> = synthetic::uniform("pixel_values", 1, 3 * h * w);
        let pixels = Tensor::from_slice(&ctx, &data, &[1, 3, h, w]).expect("upload");
        let run = || {
            let t = Instant::now();
            let depth = model.forward(&ctx, &pixels).expect("forward");
            ctx.sync().expect("sync");
            drop(depth);
            t.elapsed().as_secs_f64()
        };
        let first = run();
        let mut samples: Vec<f64> = (0..REPS).map(|_| run()).collect();
        samples.sort_by(f64::total_cmp);
        println!(
            "| Depth-Anything-V2-Small | {h}x{w} | {first:.2} | {:.2} |",
            samples[REPS / 2]
        );
        if profile_kernels && (h, w) == (518, 518) {
            ctx.set_kernel_profiling(true);
            run();
            profiles.push(KernelTime::table(&ctx.kernel_profile()));
            ctx.set_kernel_profiling(false);
        }
    }
    for table in profiles {
        println!("\nKernels of one 518x518 frame, each dispatch timed alone:\n\n{table}");
    }
}
