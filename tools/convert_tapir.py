#!/usr/bin/env python3
"""Converts an official TAPIR / BootsTAPIR PyTorch checkpoint (.pt) to safetensors.

The published PyTorch checkpoints (storage.googleapis.com/dm-tapnet/, Apache-2.0) are plain fp32
state_dicts of tapnet/torch/tapir_model.py; the names are kept (`resnet_torch.*`,
`torch_cost_volume_track_mods.*`, `torch_pips_mixer.*`, `extra_convs.*`):

    tapir_checkpoint_panning.pt             TAPIR           31,072,327 parameters
    bootstap/bootstapir_checkpoint_v2.pt    BootsTAPIR      54,699,335 parameters, 218,886,140 B
    bootstap/causal_bootstapir_checkpoint.pt  online (causal) BootsTAPIR

    python3 tools/convert_tapir.py bootstapir_checkpoint_v2.pt bootstapir_v2.safetensors

The variant is reported from the shapes (mixer input 486 = TAPIR, 535 = BootsTAPIR; ExtraConvs
present or not). Causal and offline BootsTAPIR have the same shapes: the file name is recorded in
the metadata, and the tracker takes causal/offline as an explicit option. The Haiku `.npy`
checkpoints (other names, transposed layouts) are not handled here. Needs torch and safetensors
(tools/requirements-tapir.txt); the pickle is loaded with weights_only=True.
"""
import argparse
import os
import sys

import torch
from safetensors.torch import save_file


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pt")
    ap.add_argument("out")
    args = ap.parse_args()
    state = torch.load(args.pt, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "torch_pips_mixer.linear.weight" not in state:
        sys.exit(f"{args.pt}: no 'torch_pips_mixer.linear.weight': not a TAPIR state_dict")
    mixer_in = state["torch_pips_mixer.linear.weight"].shape[1]
    extra = any(k.startswith("extra_convs.") for k in state)
    variant = {(486, False): "TAPIR", (535, True): "BootsTAPIR"}.get((mixer_in, extra))
    if variant is None:
        sys.exit(f"{args.pt}: mixer input {mixer_in} with extra_convs={extra} is no known variant")
    tensors = {k: v.detach().to(torch.float32).contiguous() for k, v in state.items()}
    params = sum(v.numel() for v in tensors.values())
    save_file(tensors, args.out, metadata={"source": os.path.basename(args.pt), "variant": variant})
    print(f"{args.out}: {variant}, {len(tensors)} tensors, {params:,} parameters")


if __name__ == "__main__":
    main()
