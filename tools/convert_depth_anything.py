#!/usr/bin/env python3
"""Converts an original Depth-Anything checkpoint (.pth) to safetensors for splatting-tapir.

The original repositories (LiheYoung/Depth-Anything, DepthAnything/Depth-Anything-V2 and its
metric_depth models) publish PyTorch pickles such as `depth_anything_v2_vits.pth`. The tensor
names are kept as they are (`pretrained.blocks.N.attn.qkv.weight`, `depth_head.scratch...`):
the Rust loader understands that naming (src/depth/naming.rs). Hugging Face `*-hf` repositories
already ship `model.safetensors` and need no conversion.

    python3 tools/convert_depth_anything.py depth_anything_v2_vits.pth depth_anything_v2_vits.safetensors

Needs torch and safetensors (tools/requirements-depth.txt). The pickle is loaded with
`weights_only=True`, so no code from the file runs.
"""
import argparse
import sys

import torch
from safetensors.torch import save_file

ENCODERS = {384: "vits", 768: "vitb", 1024: "vitl", 1536: "vitg"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pth")
    ap.add_argument("out")
    args = ap.parse_args()
    state = torch.load(args.pth, map_location="cpu", weights_only=True)
    for key in ("model", "state_dict"):
        if isinstance(state, dict) and key in state and isinstance(state[key], dict):
            state = state[key]
    # Some training checkpoints prefix every name with "module." (DataParallel).
    state = {k.removeprefix("module."): v for k, v in state.items() if torch.is_tensor(v)}
    if "pretrained.cls_token" not in state:
        sys.exit(f"{args.pth}: no 'pretrained.cls_token': not an original Depth-Anything checkpoint")
    width = state["pretrained.patch_embed.proj.weight"].shape[0]
    blocks = 1 + max(int(k.split(".")[2]) for k in state if k.startswith("pretrained.blocks."))
    tensors = {k: v.detach().to(torch.float32).contiguous() for k, v in state.items()}
    save_file(tensors, args.out, metadata={"source": args.pth, "naming": "depth-anything-original"})
    encoder = ENCODERS.get(width, f"width {width}")
    print(f"{args.out}: {len(tensors)} tensors, encoder {encoder}, {blocks} blocks")
    print("pass --v1 for Depth-Anything V1 checkpoints and --metric <max depth> for metric ones")


if __name__ == "__main__":
    main()
