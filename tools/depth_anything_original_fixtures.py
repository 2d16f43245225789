#!/usr/bin/env python3
"""Writes the fixture that checks original Depth-Anything checkpoints (the
`depth_anything_vits14.pth` layout) against the original repository's own code,
at a non-square size, loaded with the engine's default options.

The reference is LiheYoung/Depth-Anything at commit 1d03336 (`depth_anything/dpt.py`,
DINOv2 from its bundled `torchhub/facebookresearch_dinov2_main`, built with
pretrained=False so nothing is downloaded), ViT-S as its run.py configures it
(features 64, out_channels [48, 96, 192, 384]). Every parameter is filled from the
seeded generator in tools/synthetic.py under the model's real state_dict names, so
the Rust test regenerates the identical checkpoint from the committed key list.

Pinned: torch 2.5.1, numpy 2.4.6, safetensors 0.8.0, huggingface_hub 0.36.0 (dpt.py
imports it). Run from the repository root:

    git clone https://github.com/LiheYoung/Depth-Anything /tmp/da-src
    git -C /tmp/da-src checkout 1d03336
    python3 tools/depth_anything_original_fixtures.py --repo /tmp/da-src

Writes tests/fixtures/depth/original_v1_vits_196x280.{safetensors,tensors.json}: the
depth [1,98,140] (every 2nd pixel; ReLU leaves about a sixth of it non-zero), the
tokens after the embedding (every 4th) and the patch tokens of the four tapped layers
after the final norm (every 8th) of pixel_values [1,3,196,280] (the generator's uniform
"pixel_values" tensor times 2, which the test regenerates), and the state_dict names and
shapes in order.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
from safetensors.numpy import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import synthetic  # noqa: E402

OUT = os.path.join(HERE, "..", "tests", "fixtures", "depth")
SEED = 20241214
NAME = "original_v1_vits_196x280"
H, W = 196, 280


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repo", required=True, help="a LiheYoung/Depth-Anything checkout")
    args = ap.parse_args()
    repo = os.path.abspath(args.repo)
    out = os.path.abspath(OUT)
    sys.path.insert(0, repo)
    os.chdir(repo)  # dpt.py loads its DINOv2 from the relative torchhub/ folder
    from depth_anything.dpt import DPT_DINOv2  # noqa: E402

    torch.set_num_threads(2)
    model = DPT_DINOv2(encoder="vits", features=64, out_channels=[48, 96, 192, 384],
                       localhub=True).eval()
    names = []
    with torch.no_grad():
        for k, p in model.state_dict().items():
            p.copy_(torch.from_numpy(synthetic.values(k, tuple(p.shape), SEED)))
            names.append([k, list(p.shape)])
    pixels = synthetic.uniform("pixel_values", SEED, 3 * H * W).reshape(1, 3, H, W)
    pixels = (pixels * np.float32(2.0)).astype(np.float32)
    x = torch.from_numpy(pixels)
    with torch.no_grad():
        depth = model(x)
        # The tokens after the patch embedding and the scale_factor position
        # interpolation, and the four tapped layers after the final norm.
        tokens = model.pretrained.prepare_tokens_with_masks(x)
        taps = model.pretrained.get_intermediate_layers(x, 4, return_class_token=True)
    saved = {"depth_sub2": depth.numpy()[:, ::2, ::2],
             "embeddings_sub4": tokens.numpy()[:, ::4, :]}
    for i, (patches, _) in enumerate(taps):
        saved[f"feature_maps.{i}_sub8"] = patches.numpy()[:, ::8, :]
    save_file({k: np.ascontiguousarray(v.astype(np.float32)) for k, v in saved.items()},
              os.path.join(out, f"{NAME}.safetensors"))
    with open(os.path.join(out, f"{NAME}.tensors.json"), "w") as f:
        json.dump(names, f)
    print(NAME, tuple(depth.shape), float(depth.mean()), float(depth.std()), len(names), "tensors")


if __name__ == "__main__":
    main()
