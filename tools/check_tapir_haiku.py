#!/usr/bin/env python3
"""Checks tools/convert_tapir.py's Haiku (.npy) path against tapnet's JAX and torch TAPIR.

For each variant it builds tapnet's JAX TAPIR (tapnet/models/tapir_model.py) with Haiku,
initialises it with a seed, perturbs every parameter that init leaves constant (zero biases and
offsets, unit scales, the zero-initialised second conv of each ExtraConvs layer) so that every
mapping is exercised, and saves {'params': ..., 'state': ...} with np.save, the format of the
official checkpoints that tapnet's colabs read with np.load(path, allow_pickle=True).item().
It then converts that file with tools/convert_tapir.py (the command line, as a user runs it),
loads the safetensors into tapnet's torch TAPIR (tapnet/torch/tapir_model.py, strict: the key
set must be exactly the torch state_dict's) and runs both models on one random video with random
query points, comparing feature grids, tracks, occlusion and expected_dist. It also checks that
the converter names a missing Haiku module and a misshapen parameter.

Variants (JAX kwargs as in tapnet's colabs and configs; torch kwargs to match):
    tapir               pyramid_level=0                                  (configs/tapir_config.py)
    bootstapir          pyramid_level=1, extra_convs=True, softmax_temperature=10.0
                        (configs/tapir_bootstrap_config.py, colabs/tapir_demo.ipynb)
    causal_bootstapir   as bootstapir plus use_causal_conv=True (colabs/causal_tapir_demo.ipynb;
                        torch spells it use_casual_conv)
bilinear_interp_with_depthwise_conv=False in all (the gather path, which torch implements).

The video is square: tapnet's torch port divides both patch coordinates by the grid height
(utils.map_coordinates_2d), which differs from JAX only on non-square grids. Both models
resize the video to initial_resolution (default here = --size, 128; the checkpoints use 256 and
the weights do not depend on it) before the ResNet, so --size sets the work.

Needs the tapnet source (a checkout holding tapnet/models, tapnet/utils, tapnet/torch) and the
versions pinned in tools/requirements-tapir-haiku.txt (Python 3.11):
    jax[cpu]==0.10.2 (jaxlib 0.10.2), dm-haiku==0.0.17, chex==0.1.92, einops==0.8.2,
    optax==0.2.9, numpy==2.4.6, torch==2.5.1, safetensors==0.8.0, dm-tree==0.1.10, einshape==1.0

    python3.11 -m venv /work/venv-jax
    /work/venv-jax/bin/pip install -r tools/requirements-tapir-haiku.txt
    nice -n 19 /work/venv-jax/bin/python tools/check_tapir_haiku.py --tapnet /tmp/tapnet_full

Exits non-zero when a difference exceeds --tol-px (tracks, pixels of the video) or --tol
(logits, features).
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

VARIANTS = {
    "tapir": (
        dict(pyramid_level=0),
        dict(pyramid_level=0, extra_convs=False, softmax_temperature=20.0),
    ),
    "bootstapir": (
        dict(pyramid_level=1, extra_convs=True, softmax_temperature=10.0),
        dict(pyramid_level=1, extra_convs=True, softmax_temperature=10.0),
    ),
    "causal_bootstapir": (
        dict(pyramid_level=1, extra_convs=True, softmax_temperature=10.0, use_causal_conv=True),
        dict(pyramid_level=1, extra_convs=True, softmax_temperature=10.0, use_casual_conv=True),
    ),
}
EXPECTED_VARIANT = {"tapir": "TAPIR", "bootstapir": "BootsTAPIR", "causal_bootstapir": "BootsTAPIR"}


def perturb(params, rng):
    """Plain {module: {name: float32 array}}, every constant-initialised leaf made random."""
    out = {}
    for module, entries in params.items():
        out[module] = {}
        for name, v in entries.items():
            v = np.array(v, dtype=np.float32)
            if v.size and np.all(v == v.flat[0]):
                if v.ndim == 1:
                    v = v + 0.1 * rng.standard_normal(v.shape, dtype=np.float32)
                else:
                    fan_in = int(np.prod(v.shape[:-1]))
                    v = v + rng.standard_normal(v.shape, dtype=np.float32) / np.sqrt(fan_in)
            out[module][name] = v
    return out


def maxdiff(a, b):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise SystemExit(f"shape mismatch {a.shape} vs {b.shape}")
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def check_errors(convert_mod, params, workdir):
    """The converter must name a missing module and a misshapen param."""
    mod = "tapir/~/pips_mlp_mixer/block_3/mlp1_up_1"
    broken = {k: v for k, v in params.items() if k != mod}
    path = os.path.join(workdir, "missing.npy")
    np.save(path, {"params": broken, "state": {}}, allow_pickle=True)
    try:
        convert_mod.convert(path, os.path.join(workdir, "x.safetensors"))
        raise SystemExit("converter accepted a checkpoint with a missing module")
    except convert_mod.ConversionError as e:
        assert mod in str(e) and "missing" in str(e), e
        print(f"  error check (missing module): {e}")
    conv = "tapir/~/resnet/~/block_group_1/~/block_0/~/conv_0"
    broken = {k: dict(v) for k, v in params.items()}
    broken[conv]["w"] = broken[conv]["w"][:, :, :, :100]
    np.save(path, {"params": broken, "state": {}}, allow_pickle=True)
    try:
        convert_mod.convert(path, os.path.join(workdir, "x.safetensors"))
        raise SystemExit("converter accepted a misshapen param")
    except convert_mod.ConversionError as e:
        s = str(e)
        assert f"{conv}/w" in s and "(3, 3, 64, 100)" in s and "(3, 3, 64, 128)" in s, e
        print(f"  error check (shape): {e}")


def run_variant(name, args, workdir, convert_mod):
    import haiku as hk
    import jax
    import jax.numpy as jnp
    import torch
    from safetensors.torch import load_file
    from tapnet.models import tapir_model as jax_tapir
    from tapnet.torch import tapir_model as torch_tapir

    jax_kw, torch_kw = VARIANTS[name]
    size = args.size
    res = (args.resolution or size,) * 2
    jax_kw = dict(jax_kw, bilinear_interp_with_depthwise_conv=False, initial_resolution=res)
    torch_kw = dict(torch_kw, bilinear_interp_with_depthwise_conv=False, initial_resolution=res)
    print(f"== {name}: JAX {jax_kw}\n   torch {torch_kw}")

    rng = np.random.default_rng(args.seed)
    video = rng.uniform(-1, 1, (1, args.frames, size, size, 3)).astype(np.float32)
    qp = np.stack([
        rng.integers(0, args.frames, args.points).astype(np.float32),
        rng.uniform(0, size, args.points).astype(np.float32),
        rng.uniform(0, size, args.points).astype(np.float32),
    ], axis=-1)[None]  # [1, N, (t, y, x)] in video pixels

    def forward(video, qp):
        model = jax_tapir.TAPIR(**jax_kw)
        out = model(video, is_training=False, query_points=qp, query_chunk_size=64)
        grids = model.get_feature_grids(video, is_training=False)
        return out, grids

    fn = hk.transform_with_state(forward)
    t0 = time.time()
    params, state = jax.jit(fn.init)(jax.random.PRNGKey(args.seed), video, qp)
    params = perturb(jax.device_get(params), rng)
    state = jax.tree_util.tree_map(np.asarray, jax.device_get(state))
    npy = os.path.join(workdir, f"{name}.npy")
    np.save(npy, {"params": params, "state": state}, allow_pickle=True)
    ckpt = np.load(npy, allow_pickle=True).item()  # as tapnet's colabs load it
    n_haiku = sum(v.size for m in ckpt["params"].values() for v in m.values())
    print(f"  haiku: {len(ckpt['params'])} modules, {n_haiku:,} parameters, "
          f"state {sorted(ckpt['state'])}; init {time.time() - t0:.1f}s")

    st = os.path.join(workdir, f"{name}.safetensors")
    cmd = [sys.executable, os.path.join(HERE, "convert_tapir.py"), npy, st]
    print("  $ " + " ".join(cmd))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    print("  " + (proc.stdout + proc.stderr).strip().replace("\n", "\n  "))
    if proc.returncode:
        raise SystemExit(f"convert_tapir.py failed ({proc.returncode})")

    t0 = time.time()
    (jout, jgrids), _ = jax.jit(fn.apply)(
        ckpt["params"], ckpt["state"], jax.random.PRNGKey(1), video, qp)
    jout = jax.device_get(jout)
    jgrids = jax.device_get(jgrids)
    print(f"  JAX forward {time.time() - t0:.1f}s")

    tensors = load_file(st)
    model = torch_tapir.TAPIR(**torch_kw).eval()
    want = model.state_dict()
    missing = sorted(set(want) - set(tensors))
    extra = sorted(set(tensors) - set(want))
    if missing or extra:
        raise SystemExit(f"key mismatch: missing {missing[:5]}, extra {extra[:5]}")
    for k, v in want.items():
        if tuple(v.shape) != tuple(tensors[k].shape):
            raise SystemExit(f"{k}: torch {tuple(v.shape)} vs converted {tuple(tensors[k].shape)}")
    model.load_state_dict(tensors, strict=True)
    n_torch = sum(v.numel() for v in tensors.values())
    assert n_torch == n_haiku, (n_torch, n_haiku)
    t0 = time.time()
    torch.manual_seed(args.seed)
    with torch.no_grad():
        tv, tq = torch.from_numpy(video), torch.from_numpy(qp)
        tout = model(tv, tq, is_training=False, query_chunk_size=64)
        tgrids = model.get_feature_grids(tv, is_training=False)
    print(f"  torch: {len(tensors)} tensors, {n_torch:,} parameters; forward {time.time() - t0:.1f}s")

    diffs = {
        "lowres feature grid": maxdiff(jgrids.lowres[-1], tgrids.lowres[-1].numpy()),
        "hires feature grid": maxdiff(jgrids.hires[-1], tgrids.hires[-1].numpy()),
        "tracks (px)": maxdiff(jout["tracks"], tout["tracks"].numpy()),
        "occlusion": maxdiff(jout["occlusion"], tout["occlusion"].numpy()),
        "expected_dist": maxdiff(jout["expected_dist"], tout["expected_dist"].numpy()),
        "unrefined tracks (px), all iterations": max(
            maxdiff(a, b.numpy()) for a, b in zip(jout["unrefined_tracks"], tout["unrefined_tracks"])),
        "unrefined occlusion, all iterations": max(
            maxdiff(a, b.numpy()) for a, b in zip(jout["unrefined_occlusion"], tout["unrefined_occlusion"])),
    }
    spread = float(np.ptp(np.asarray(jout["tracks"])))
    ok = True
    for k, d in diffs.items():
        tol = args.tol_px if "px" in k else args.tol
        ok &= d <= tol
        print(f"  max |JAX - torch| {k:40s} {d:.3e}  (tol {tol:g})")
    print(f"  (tracks span {spread:.1f} px; occlusion logits in "
          f"[{np.min(jout['occlusion']):.2f}, {np.max(jout['occlusion']):.2f}])")
    if name == args.variants[0]:
        check_errors(convert_mod, params, workdir)
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tapnet", required=True,
                    help="directory holding the tapnet package (tapnet/models, tapnet/torch)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--size", type=int, default=128, help="square video side (multiple of 8)")
    ap.add_argument("--resolution", type=int, default=0,
                    help="initial_resolution side of both models (default: --size)")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tol-px", type=float, default=1e-3)
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--keep", help="write the .npy / .safetensors files here (default: a temp dir)")
    args = ap.parse_args()

    sys.path.insert(0, os.path.abspath(args.tapnet))
    sys.path.insert(0, HERE)
    import jax
    import haiku
    import torch
    import convert_tapir

    jax.config.update("jax_platforms", "cpu")
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    print(f"jax {jax.__version__}, dm-haiku {haiku.__version__}, torch {torch.__version__}, "
          f"numpy {np.__version__}")
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or tmp
        os.makedirs(workdir, exist_ok=True)
        for name in args.variants:
            ok &= run_variant(name, args, workdir, convert_tapir)
    print("OK" if ok else "FAILED")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
