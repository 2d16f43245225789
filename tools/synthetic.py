"""Deterministic random checkpoints, identical to `src/gpu/synthetic.rs`.

Element i of tensor `name` is offset + scale * u, u in [-1, 1) from SplitMix64 seeded by
FNV-1a(name) ^ seed (all arithmetic mod 2^64, values exact in float32). The Rust tests
regenerate the same full-size files, so only small inputs/outputs are committed.
"""
import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
M64 = (1 << 64) - 1


def fnv1a(s: str) -> int:
    h = 0xCBF29CE484222325
    for b in s.encode("utf-8"):
        h = ((h ^ b) * 0x100000001B3) & M64
    return h


def uniform(name: str, seed: int, n: int) -> np.ndarray:
    state = np.uint64(fnv1a(name) ^ seed)
    with np.errstate(over="ignore"):
        z = state + (np.arange(1, n + 1, dtype=np.uint64) * GOLDEN)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    u = (z >> np.uint64(40)).astype(np.float32) / np.float32(1 << 24)
    return u * np.float32(2.0) - np.float32(1.0)


def standard_init(name: str, shape) -> tuple[float, float]:
    """(offset, scale) exactly as `Init::standard` in Rust."""
    last = name.rsplit(".", 1)[-1]
    rank1 = len(shape) <= 1
    is_norm = "norm" in name or ".bn" in name or "ln" in name
    if last == "lambda1" or (last == "gamma" and not is_norm):
        return 0.5, 0.3
    if rank1 and last == "weight":
        return 1.0, 0.2
    if rank1:
        return 0.0, 0.1
    if last in ("weight", "kernel", "w"):
        fan_in = int(np.prod(shape[1:])) if len(shape) > 1 else 1
        return 0.0, float(np.float32(np.sqrt(3.0 / max(fan_in, 1))))
    return 0.0, 1.0


def values(name: str, shape, seed: int) -> np.ndarray:
    offset, scale = standard_init(name, shape)
    n = int(np.prod(shape)) if len(shape) else 1
    v = np.float32(offset) + np.float32(scale) * uniform(name, seed, n)
    return v.astype(np.float32).reshape(shape)


if __name__ == "__main__":
    # The bit patterns `src/gpu/synthetic.rs`'s unit test checks.
    print(hex(fnv1a("a")))
    print([hex(x) for x in uniform("backbone.embeddings.cls_token", 7, 4).view(np.uint32)])
    print([hex(x) for x in values("x.weight", (3, 4), 1).ravel()[:4].view(np.uint32)])
