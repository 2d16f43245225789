#!/usr/bin/env python3
"""Writes the JAX TAPIR / BootsTAPIR fixtures in tests/fixtures/tapir/: tapnet's Haiku model (the
code the official checkpoints were trained with) on a non-square video whose motion is known.

Why a second generator beside tools/tapir_fixtures.py (tapnet's torch port):
- the JAX model is what the checkpoints come from, and it differs from the torch port where the
  project's defaults follow JAX: patch sampling on non-square grids (the torch port divides x by
  the grid height) and the video resize (jax.image.resize antialiases when it shrinks; torch's
  F.interpolate does not);
- with the standard seeded weights every track collapses into one corner off the query frame, so
  a parity check there tests arithmetic, not tracking. Here the weights follow `motion_values`
  (tools/tapir_fixtures.py): the cost-volume head's two regression convs take the absolute value
  of their seeded weights, so the heatmap rises with feature similarity, and the mixer's output
  layer is scaled by 0.1, so refinement moves tracks by a fraction of a pixel instead of throwing
  them away. The video `shift_192x320` is a seeded blob texture panned by (6, 10) px a frame, a
  whole feature cell at TAPIR's 256x256 initial resolution, so tracks have an exact truth; the
  generator checks that the JAX tracks follow it (see MOTION_*).

The Haiku parameters are the torch-named seeded values (as the Rust tests regenerate them) moved
into Haiku's layout: tools/convert_tapir.py's Haiku -> torch mapping is inverted element by
element (each Haiku leaf filled with its element indices, converted, read back), and the round
trip is checked to be exact.

Per case `jax_<variant>_192x320.safetensors`: query_points [1,N,3] (t, y, x) pixels, tracks
[1,N,T,2], occlusion, expected_dist [1,N,T], unrefined_tracks.i / unrefined_occlusion.i /
unrefined_expected_dist.i; `<name>.json` with the variant, frames, resolutions, temperature,
the init ("motion") and the pan per frame.

Pinned as tools/requirements-tapir-haiku.txt (+ pillow==11.3.0), tapnet at c2cbab81:
    python3.11 -m venv /work/venv-jax
    /work/venv-jax/bin/pip install -r tools/requirements-tapir-haiku.txt pillow==11.3.0
    git clone https://github.com/google-deepmind/tapnet /tmp/tapnet-src  # checkout c2cbab81
    /work/venv-jax/bin/python tools/tapir_jax_fixtures.py --tapnet /tmp/tapnet-src
"""
import argparse
import json
import os
import sys
import time

import numpy as np
from PIL import Image
from safetensors.numpy import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import tapir_fixtures  # noqa: E402

OUT = tapir_fixtures.OUT
SEED = tapir_fixtures.SEED
FRAMES = "shift_192x320"
SIZE = (192, 320)
NUM_FRAMES = 6
PAN = (6, 10)  # (dy, dx) px per frame: 8 px = one lowres cell at 256x256 in both directions
# The JAX tracks must follow the pan: over in-frame points off their query frame, at least this
# share within MOTION_PX of the truth (a collapsed fixture has almost none).
MOTION_PX = 8.0
MOTION_SHARE = 0.7
CASES = [("jax_tapir_192x320", "tapir", 16), ("jax_bootstapir_192x320", "bootstapir", 16)]


def blob_texture(h, w, seed=7):
    """Seeded coloured Gaussian blobs (2-10 px): texture at every scale TAPIR's features see."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.zeros((h, w, 3), np.float32)
    for _ in range(h * w // 80):
        cy, cx, s = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(2, 10)
        colour = rng.uniform(-1, 1, 3).astype(np.float32)
        img += colour * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * s * s))[..., None]
    img = img / np.abs(img).max() * 1.5
    return (np.clip(img, -1, 1) * 127.5 + 127.5).astype(np.uint8)


def write_video():
    """The panned crops as frame_<t>.png; returns [T, H, W, 3] uint8."""
    h, w = SIZE
    src = blob_texture(h + PAN[0] * (NUM_FRAMES - 1), w + PAN[1] * (NUM_FRAMES - 1))
    folder = os.path.join(OUT, FRAMES)
    os.makedirs(folder, exist_ok=True)
    frames = []
    for t in range(NUM_FRAMES):
        crop = src[PAN[0] * t:PAN[0] * t + h, PAN[1] * t:PAN[1] * t + w]
        Image.fromarray(crop).save(os.path.join(folder, f"frame_{t}.png"))
        frames.append(crop)
    return np.stack(frames)


def truth(q, t):
    """[N, T, (x, y)] where the pan takes each (t, y, x) query."""
    dt = np.arange(t)[None, :] - q[:, :1]
    return np.stack([q[:, 2:3] - dt * PAN[1], q[:, 1:2] - dt * PAN[0]], axis=-1)


def motion_report(q, tracks, h, w):
    """(share within MOTION_PX, median error, median error of tracks that never move)."""
    t = tracks.shape[1]
    gt = truth(q, t)
    inside = (gt[..., 0] >= 0) & (gt[..., 0] <= w - 1) & (gt[..., 1] >= 0) & (gt[..., 1] <= h - 1)
    scored = inside & (np.arange(t)[None, :] != q[:, :1])
    err = np.linalg.norm(tracks - gt, axis=-1)[scored]
    still = np.linalg.norm(q[:, None, [2, 1]] - gt, axis=-1)[scored]
    return float((err < MOTION_PX).mean()), float(np.median(err)), float(np.median(still))


def haiku_from_torch(convert_tapir, template, torch_values):
    """Haiku params (template's tree) holding `torch_values` through the inverse of
    convert_tapir.haiku_to_torch, found element by element."""
    leaves = [(m, n) for m in sorted(template) for n in sorted(template[m])]
    index = {m: {} for m in template}
    owner = {m: {} for m in template}
    for i, (m, n) in enumerate(leaves):
        shape = np.shape(template[m][n])
        index[m][n] = np.arange(int(np.prod(shape)), dtype=np.float32).reshape(shape)
        owner[m][n] = np.full(shape, i, dtype=np.float32)
    by_index, _, _ = convert_tapir.haiku_to_torch("index", index)
    by_owner, _, _ = convert_tapir.haiku_to_torch("owner", owner)
    assert set(by_index) == set(torch_values), "torch names differ from the converter's"
    params = {m: {n: np.full(np.shape(template[m][n]), np.nan, np.float32) for n in template[m]}
              for m in template}
    for name, value in torch_values.items():
        src = by_owner[name].numpy().ravel().astype(np.int64)
        assert np.all(src == src[0]), f"{name} comes from more than one Haiku leaf"
        m, n = leaves[src[0]]
        params[m][n].ravel()[by_index[name].numpy().ravel().astype(np.int64)] = value.ravel()
    for m, n in leaves:
        assert not np.isnan(params[m][n]).any(), f"{m}/{n} is not filled by any torch tensor"
    back, _, unused = convert_tapir.haiku_to_torch("round trip", params)
    assert not unused, unused
    for name, value in torch_values.items():
        assert np.array_equal(back[name].numpy(), value), f"{name} does not round-trip"
    return params


def run_case(name, variant, n_queries, args, video_u8):
    import haiku as hk
    import jax
    import torch
    import check_tapir_haiku
    import convert_tapir
    from tapnet.models import tapir_model as jax_tapir
    from tapnet.torch import tapir_model as torch_tapir

    jax_kw, torch_kw = check_tapir_haiku.VARIANTS[variant]
    jax_kw = dict(jax_kw, bilinear_interp_with_depthwise_conv=False)
    t, h, w, _ = video_u8.shape
    video = (video_u8.astype(np.float32) / 255.0 * 2.0 - 1.0)[None]
    q = tapir_fixtures.queries(t, h, w, n_queries, len(name))[None]

    model = torch_tapir.TAPIR(**torch_kw).eval()
    torch_values = {k: tapir_fixtures.motion_values(k, tuple(p.shape))
                    for k, p in model.state_dict().items()}

    def forward(video, qp):
        m = jax_tapir.TAPIR(**jax_kw)
        return m(video, is_training=False, query_points=qp, query_chunk_size=64)

    fn = hk.transform_with_state(forward)
    started = time.time()
    template, state = jax.jit(fn.init)(jax.random.PRNGKey(0), video, q)
    params = haiku_from_torch(convert_tapir, jax.device_get(template), torch_values)
    out, _ = jax.jit(fn.apply)(params, jax.device_get(state), jax.random.PRNGKey(1), video, q)
    out = jax.tree_util.tree_map(np.asarray, jax.device_get(out))
    print(f"{name}: JAX {jax_kw}, {time.time() - started:.1f} s")

    share, median, still = motion_report(q[0], out["tracks"][0], h, w)
    print(f"  follows the pan: {share:.0%} within {MOTION_PX:g} px, median error {median:.2f} px "
          f"(tracks that stayed put: {still:.1f} px)")
    assert share >= MOTION_SHARE, f"{name}: only {share:.0%} of tracks follow the pan"
    moved = np.linalg.norm(out["tracks"] - out["unrefined_tracks"][0], axis=-1)
    print(f"  refinement moves tracks by {np.median(moved):.3f} px (median), {moved.max():.3f} max")

    # The torch port on the same weights, for the record: where it differs is what the JAX
    # conventions (raster patch sampling, antialiased resize) change.
    model.load_state_dict({k: torch.from_numpy(v) for k, v in torch_values.items()})
    with torch.no_grad():
        tout = model(torch.from_numpy(video), torch.from_numpy(q), query_chunk_size=64)
    print(f"  torch port: max |tracks - JAX| {np.abs(tout['tracks'].numpy() - out['tracks']).max():.3f}"
          " px")

    tensors = tapir_fixtures.output_tensors(q, out)
    save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()},
              os.path.join(OUT, f"{name}.safetensors"))
    from tapnet.utils import model_utils
    resolutions = [(256, 256)] + list(model_utils.generate_default_resolutions((h, w), (256, 256)))
    meta = {"variant": variant, "frames": FRAMES, "seed": SEED, "init": "motion",
            "pan_px_per_frame": list(PAN), "model": "tapnet JAX (Haiku) c2cbab81",
            "softmax_temperature": jax_kw.get("softmax_temperature", 20.0),
            "resolutions": [list(r) for r in resolutions]}
    with open(os.path.join(OUT, f"{name}.json"), "w") as f:
        json.dump(meta, f, indent=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tapnet", required=True, help="path of a google-deepmind/tapnet checkout")
    ap.add_argument("--only", nargs="*", help="case names to (re)write; default all")
    args = ap.parse_args()
    sys.path.insert(0, os.path.abspath(args.tapnet))
    import jax

    jax.config.update("jax_platforms", "cpu")
    video = write_video()
    for name, variant, n in CASES:
        if not args.only or name in args.only:
            run_case(name, variant, n, args, video)


if __name__ == "__main__":
    main()
