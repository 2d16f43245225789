"""PyTorch-on-CPU peer for `cargo bench --bench engine`: the same shapes, the
same median-of-7 after a warm-up, printed as the same Markdown rows.

Pinned: torch==2.5.1 (CPU execution of the PyPI wheel), numpy. Run:
    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install torch==2.5.1
    /tmp/venv/bin/python tools/bench_torch.py
"""
import statistics
import time

import torch
import torch.nn.functional as F

REPS = 7


def timed(fn):
    fn()
    samples = []
    for _ in range(REPS):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def row(case, shape, secs, flops):
    print(f"| {case} | {shape} | torch {torch.__version__} CPU | {secs * 1e3:.1f} | {flops / secs / 1e9:.1f} |")


def main():
    torch.manual_seed(0)
    print(f"threads: {torch.get_num_threads()}, {torch.__config__.parallel_info().splitlines()[0]}\n")
    print("| case | shape | kernel | ms | GFLOP/s |")
    print("|---|---|---|---:|---:|")
    with torch.inference_mode():
        for case, m, k, n, trans_b in [
            ("matmul", 1024, 1024, 1024, False),
            ("matmul, B transposed", 1024, 1024, 1024, True),
            ("ViT-S qkv", 1370, 384, 1152, True),
            ("ViT-S MLP fc1", 1370, 384, 1536, True),
            ("ViT-S MLP fc2", 1370, 1536, 384, True),
        ]:
            a = torch.rand(m, k) - 0.5
            b = torch.rand(n, k) - 0.5 if trans_b else torch.rand(k, n) - 0.5
            fn = (lambda: F.linear(a, b)) if trans_b else (lambda: a @ b)
            row(case, f"{m}x{k}x{n}", timed(fn), 2.0 * m * n * k)
        x = torch.rand(1, 128, 64, 64) - 0.5
        w = torch.rand(128, 128, 3, 3) - 0.5
        bias = torch.rand(128)
        row("conv2d 3x3", "1x128x64x64 -> 128", timed(lambda: F.conv2d(x, w, bias, padding=1)), 2.0 * 128 * 128 * 9 * 64 * 64)
        q = torch.rand(1, 6, 1370, 64) - 0.5
        kk = torch.rand(1, 6, 1370, 64) - 0.5
        v = torch.rand(1, 6, 1370, 64) - 0.5
        row("attention", "1370 tok x 6 heads x 64", timed(lambda: F.scaled_dot_product_attention(q, kk, v)), 4.0 * 1370 * 1370 * 6 * 64)


if __name__ == "__main__":
    main()
