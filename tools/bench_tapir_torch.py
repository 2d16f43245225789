#!/usr/bin/env python3
"""PyTorch-CPU peer of `cargo bench --bench track`: tapnet's torch TAPIR and BootsTAPIR.

Same networks (tapnet/torch/tapir_model.py at c2cbab81), random weights (timing does not depend
on them), 50 random frames at 256x256, uniform random queries, query_chunk_size 64,
torch.inference_mode, all CPU threads unless --threads. Times a first call with 64 points, the
same call again, then --points points, with the feature grids timed apart from the rest.

    pip install -r tools/requirements-tapir.txt
    python3 tools/bench_tapir_torch.py --tapnet /path/to/tapnet [--threads N] [--points 1024]
"""
import argparse
import os
import sys
import time

import torch

FRAMES, SIZE = 50, 256


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tapnet", required=True, help="path of a google-deepmind/tapnet checkout")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--variants", default="tapir,bootstapir")
    args = ap.parse_args()
    sys.path.insert(0, args.tapnet)
    from tapnet.torch import tapir_model  # noqa: E402

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| model | call | points | total s | grids s | rest s |")
    print("|---|---|---:|---:|---:|---:|")
    video = torch.rand(1, FRAMES, SIZE, SIZE, 3) * 2 - 1
    for name in args.variants.split(","):
        boots = name == "bootstapir"
        model = tapir_model.TAPIR(pyramid_level=1 if boots else 0, extra_convs=boots).eval()
        for call, n in [("first", 64), ("steady", 64), ("steady", args.points)]:
            q = torch.cat([torch.randint(0, FRAMES, (1, n, 1)).float(),
                           torch.rand(1, n, 2) * SIZE], dim=-1)
            with torch.inference_mode():
                t0 = time.perf_counter()
                grids = model.get_feature_grids(video, False, None)
                t1 = time.perf_counter()
                feats = model.get_query_features(video, False, q, grids, None)
                model.estimate_trajectories(video.shape[-3:-1], False, grids, feats, q, 64)
                t2 = time.perf_counter()
            print(f"| {name} | {call} | {n} | {t2 - t0:.1f} | {t1 - t0:.1f} | {t2 - t1:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
