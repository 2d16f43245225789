#!/usr/bin/env python3
"""PyTorch-CPU peer of `cargo bench --bench depth`: transformers' Depth-Anything-V2-Small.

Same architecture (config as depth-anything/Depth-Anything-V2-Small-hf), random weights (timing
does not depend on them), torch.inference_mode, all CPU threads unless --threads. Prints the
first call and the median of the next runs at 518x518 and 518x686.

    /tmp/venv/bin/pip install -r tools/requirements-depth.txt
    /tmp/venv/bin/python tools/bench_depth_torch.py [--threads N]
"""
import argparse
import os
import sys
import time

import torch
from transformers import DepthAnythingForDepthEstimation

sys.path.insert(0, os.path.dirname(__file__))
from depth_anything_fixtures import small_config  # noqa: E402

REPS = 3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = DepthAnythingForDepthEstimation(small_config()).eval()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| model | input | first call s | steady s/frame |")
    print("|---|---|---:|---:|")
    for h, w in [(518, 518), (518, 686)]:
        x = torch.randn(1, 3, h, w)
        times = []
        with torch.inference_mode():
            for _ in range(REPS + 1):
                t = time.perf_counter()
                model(pixel_values=x)
                times.append(time.perf_counter() - t)
        steady = sorted(times[1:])[REPS // 2]
        print(f"| transformers DA-V2-Small | {h}x{w} | {times[0]:.2} | {steady:.2} |")


if __name__ == "__main__":
    main()
