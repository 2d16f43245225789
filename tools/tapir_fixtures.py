#!/usr/bin/env python3
"""Writes the TAPIR / BootsTAPIR parity fixtures in tests/fixtures/tapir/.

The reference is Google DeepMind's PyTorch TAPIR (tapnet/torch/tapir_model.py). Every parameter
is filled from the seeded generator in tools/synthetic.py (the Rust tests implement the same one
and regenerate the identical checkpoint, torch state_dict names and shapes, in a temp dir), the
model runs on small rendered videos (committed PNGs from `splatting-tapir synth`), and queries,
outputs and intermediates are saved.

Pinned: torch 2.5.1, numpy 2.4.6, safetensors 0.8.0, dm-tree 0.1.10, einshape 1.0, tapnet at
c2cbab81 (pass the checkout: only tapnet/torch is imported).

    git clone https://github.com/google-deepmind/tapnet /tmp/tapnet-src
    python3 tools/tapir_fixtures.py --tapnet /tmp/tapnet-src

Per case `<name>.safetensors` (+ `<name>.tensors.json`, the state_dict names and shapes):
  query_points [1,N,3] (t, y, x) input pixels; tracks [1,N,T,2]; occlusion, expected_dist [1,N,T]
  unrefined_tracks.i, unrefined_occlusion.i, unrefined_expected_dist.i: the cost-volume estimate
    (i = 0) and each refinement iteration before the last
  query_lowres.r, query_hires.r [1,N,C]: query features per resolution r
  lowres_sub.r, hires_sub.r: feature grids of frame 0, every 4th cell, first 8 channels
  lowres_cells.r, hires_cells.r [1,T,7,C]: every channel of every frame at the cells of cells()
and `<name>.json` with the variant, the frames folder, the refinement resolutions used.
`causal_bootstapir_192x320` is the causal BootsTAPIR tracked online (see online_case).
`tapir_192x320_raster` is the torch model with map_coordinates_2d's x normalisation corrected
(see raster_map_coordinates_2d).
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
from PIL import Image
from safetensors.numpy import save_file

sys.path.insert(0, os.path.dirname(__file__))
import synthetic  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "tests", "fixtures", "tapir")
SEED = 20241215


# The `motion` initialisation (tools/tapir_jax_fixtures.py; `write_checkpoint(.., "motion")` in
# tests/track/mod.rs): the standard seeded values, with the cost-volume regression convs made non-negative
# (the heatmap then rises with feature similarity instead of wherever random signs put it) and
# the mixer's output layer scaled down (refinement then nudges tracks instead of scattering them).
MOTION_ABS = ("torch_cost_volume_track_mods.hid1.weight", "torch_cost_volume_track_mods.hid2.weight")
MOTION_SCALED = ("torch_pips_mixer.linear_1.weight", "torch_pips_mixer.linear_1.bias")
MOTION_SCALE = np.float32(0.1)


def motion_values(name, shape):
    v = synthetic.values(name, shape, SEED)
    if name in MOTION_ABS:
        v = np.abs(v)
    if name in MOTION_SCALED:
        v = v * MOTION_SCALE
    return v.astype(np.float32)


def load_video(folder):
    names = sorted(os.listdir(folder))
    frames = [np.asarray(Image.open(os.path.join(folder, n)).convert("RGB")) for n in names]
    return np.stack(frames)  # [T, H, W, 3] uint8


def queries(t, h, w, n, seed):
    """(t, y, x) in pixels on several frames, from the shared generator."""
    u = (synthetic.uniform(f"queries{seed}", SEED, 3 * n).reshape(n, 3) + 1.0) / 2.0
    q = np.stack([np.floor(u[:, 0] * t), u[:, 1] * (h - 1), u[:, 2] * (w - 1)], axis=1)
    return q.astype(np.float32)


def case(tapir_model, name, variant, frames_dir, n_queries, query_seed):
    extra = variant == "bootstapir"
    model = tapir_model.TAPIR(pyramid_level=1 if extra else 0, extra_convs=extra).eval()
    names = []
    with torch.no_grad():
        for k, p in model.state_dict().items():
            p.copy_(torch.from_numpy(synthetic.values(k, tuple(p.shape), SEED)))
            names.append([k, list(p.shape)])
    video_u8 = load_video(frames_dir)
    t, h, w, _ = video_u8.shape
    video = torch.from_numpy(video_u8.astype(np.float32) / 255.0 * 2.0 - 1.0)[None]
    q = torch.from_numpy(queries(t, h, w, n_queries, query_seed))[None]
    with torch.no_grad():
        grids = model.get_feature_grids(video, False, None)
        qf = model.get_query_features(video, False, q, grids, None)
        out = model(video, q, query_chunk_size=64)
        out7 = model(video, q, query_chunk_size=7)
    for key in ("tracks", "occlusion", "expected_dist"):
        diff = (out[key] - out7[key]).abs().max().item()
        assert diff < 1e-4, f"chunk size changes {key} by {diff}"
    t_ = output_tensors(q, out)
    for r in range(len(qf.lowres)):
        t_[f"query_lowres.{r}"] = qf.lowres[r]
        t_[f"query_hires.{r}"] = qf.hires[r]
        t_[f"lowres_sub.{r}"] = grids.lowres[r][:, 0, ::4, ::4, :8]
        t_[f"hires_sub.{r}"] = grids.hires[r][:, 0, ::4, ::4, :8]
        for grid, g in (("lowres", grids.lowres[r]), ("hires", grids.hires[r])):
            ys, xs = cells(g.shape[2], g.shape[3])
            t_[f"{grid}_cells.{r}"] = g[:, :, ys, xs, :]
    save_file({k: np.ascontiguousarray(v.numpy().astype(np.float32)) for k, v in t_.items()},
              os.path.join(OUT, f"{name}.safetensors"))
    with open(os.path.join(OUT, f"{name}.tensors.json"), "w") as f:
        json.dump(names, f)
    meta = {"variant": variant, "frames": os.path.relpath(frames_dir, OUT), "seed": SEED,
            "softmax_temperature": model.softmax_temperature,
            "resolutions": [list(r) for r in grids.resolutions],
            "parameters": int(sum(p.numel() for p in model.parameters()))}
    with open(os.path.join(OUT, f"{name}.json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(name, meta, {k: tuple(v.shape) for k, v in t_.items() if "." not in k})


def output_tensors(q, out):
    """The saved outputs of a forward pass (torch or JAX): queries, tracks and logits, and
    every refinement iteration's estimate before the last as `unrefined_*.i`."""
    t_ = {"query_points": q, "tracks": out["tracks"], "occlusion": out["occlusion"],
          "expected_dist": out["expected_dist"]}
    for i, (tr, oc, ed) in enumerate(zip(out["unrefined_tracks"], out["unrefined_occlusion"],
                                         out["unrefined_expected_dist"])):
        t_[f"unrefined_tracks.{i}"] = tr
        t_[f"unrefined_occlusion.{i}"] = oc
        t_[f"unrefined_expected_dist.{i}"] = ed
    return t_


def cells(h, w):
    """The feature-grid cells whose every channel in every frame is saved: the four
    corners (where padding shows), the centre and two inner cells."""
    ys = [0, 0, h - 1, h - 1, h // 2, h // 3, 1]
    xs = [0, w - 1, 0, w - 1, w // 2, (2 * w) // 3, 1]
    return ys, xs


def raster_map_coordinates_2d(feats, coordinates):
    """tapnet's map_coordinates_2d with x normalised by the width.

    The torch port divides both (y, x) by the grid height before grid_sample, which stretches x
    on non-square grids; the JAX model the checkpoints come from samples at the raster
    coordinates. The `_raster` fixtures are the torch model with this one function corrected.
    """
    n, t, h, w, c = feats.shape
    x = feats.permute(0, 1, 4, 2, 3).reshape(n * t, c, h, w)
    n, p, t, s, xy = coordinates.shape
    y = coordinates.permute(0, 2, 1, 3, 4).reshape(n * t, p, s, xy)
    y = 2 * (y / torch.tensor([h, w], dtype=y.dtype)) - 1
    y = torch.flip(y, dims=(-1,)).float()
    out = torch.nn.functional.grid_sample(
        x, y, mode="bilinear", align_corners=False, padding_mode="zeros")
    _, c, _, _ = out.shape
    return out.permute(0, 2, 3, 1).reshape(n, t, p, s, c).permute(0, 2, 1, 3, 4)


def online_case(tapir_model, name, frames_dir, n_queries):
    """The causal BootsTAPIR fed frame by frame, as tapnet's live demo runs it.

    Queries on frame 0; per frame the feature grids of that frame alone, then
    estimate_trajectories with the causal context of the frames before (no query
    point pinning) and the last iteration's estimate. Saves query_points and per-frame
    tracks [1,N,T,2], occlusion and expected_dist [1,N,T].
    """
    model = tapir_model.TAPIR(pyramid_level=1, extra_convs=True, use_casual_conv=True).eval()
    with torch.no_grad():
        for k, p in model.state_dict().items():
            p.copy_(torch.from_numpy(synthetic.values(k, tuple(p.shape), SEED)))
    video_u8 = load_video(frames_dir)
    t, h, w, _ = video_u8.shape
    video = torch.from_numpy(video_u8.astype(np.float32) / 255.0 * 2.0 - 1.0)[None]
    q = queries(1, h, w, n_queries, len(name))
    q[:, 0] = 0.0
    q = torch.from_numpy(q)[None]
    outs = {"tracks": [], "occlusion": [], "expected_dist": []}
    with torch.no_grad():
        first = video[:, :1]
        feats = model.get_query_features(
            first, False, q, model.get_feature_grids(first, False, None), None)
        state = model.construct_initial_causal_state(n_queries, len(feats.resolutions) - 1)
        for f in range(t):
            frame = video[:, f:f + 1]
            grids = model.get_feature_grids(frame, False, None)
            tr = model.estimate_trajectories(frame.shape[-3:-1], False, grids, feats, None, 64,
                                             causal_context=state, get_causal_context=True)
            state = tr["causal_context"]
            for k in outs:
                outs[k].append(tr[k][-1])
    t_ = {"query_points": q}
    t_.update({k: torch.cat(v, dim=2) for k, v in outs.items()})
    save_file({k: np.ascontiguousarray(v.numpy().astype(np.float32)) for k, v in t_.items()},
              os.path.join(OUT, f"{name}.safetensors"))
    meta = {"variant": "bootstapir", "causal": True, "frames": os.path.relpath(frames_dir, OUT),
            "seed": SEED, "softmax_temperature": model.softmax_temperature,
            "resolutions": [list(r) for r in feats.resolutions]}
    with open(os.path.join(OUT, f"{name}.json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(name, meta, {k: tuple(v.shape) for k, v in t_.items()})


CASES = [
    ("tapir_256x256", "tapir", "orbit_256x256", 24),
    ("bootstapir_256x256", "bootstapir", "orbit_256x256", 24),
    ("tapir_192x320", "tapir", "forward_192x320", 16),
    ("bootstapir_192x320", "bootstapir", "forward_192x320", 16),
    ("tapir_192x320_raster", "tapir", "forward_192x320", 16),
    ("causal_bootstapir_192x320", "online", "forward_192x320", 12),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tapnet", required=True, help="path of a google-deepmind/tapnet checkout")
    ap.add_argument("--only", nargs="*", help="case names to (re)write; default all")
    args = ap.parse_args()
    sys.path.insert(0, args.tapnet)
    from tapnet.torch import tapir_model  # noqa: E402

    torch.manual_seed(0)
    torch.set_num_threads(2)
    torch_sampling = tapir_model.utils.map_coordinates_2d
    for name, variant, frames, n in CASES:
        if args.only and name not in args.only:
            continue
        tapir_model.utils.map_coordinates_2d = (
            raster_map_coordinates_2d if name.endswith("_raster") else torch_sampling)
        if variant == "online":
            online_case(tapir_model, name, os.path.join(OUT, frames), n)
            continue
        # The query seed is the name length: the _raster case reuses its base case's queries.
        case(tapir_model, name, variant, os.path.join(OUT, frames), n,
             len(name.removesuffix("_raster")))


if __name__ == "__main__":
    main()
