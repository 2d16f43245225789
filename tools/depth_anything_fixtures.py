#!/usr/bin/env python3
"""Writes the Depth-Anything parity fixtures in tests/fixtures/depth/.

The reference is Hugging Face transformers' `DepthAnythingForDepthEstimation`. Every parameter
is filled from the seeded generator in tools/synthetic.py (the Rust tests implement the same
one and regenerate the identical checkpoint, official names and shapes, in a temp dir), the
model runs on a seeded input, and the inputs, outputs and intermediate stages are saved.

Pinned versions (tools/requirements-depth.txt): transformers 4.57.6, torch 2.5.1, numpy 2.4.6,
safetensors 0.8.0, pillow 13.0.0. transformers 4.57 keeps the on-disk (legacy) tensor names in
memory; 5.x computes the same function (checked against 5.27.1's source) but needs torch >= 2.6.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install -r tools/requirements-depth.txt
    /tmp/venv/bin/python tools/depth_anything_fixtures.py

Per case `<name>`: `<name>.config.json` (the HF config, as config.to_json_file writes it) and
`<name>.safetensors` with
  pixel_values [1,3,H,W]     (tiny cases; the Small cases regenerate it: uniform "pixel_values"
                              tensor of the generator, scale 2, seed SEED)
  embeddings [1,1+N,D]       (tiny) or its first 8 tokens (Small: embeddings_head)
  feature_maps.i             tapped layers after the final layernorm (tiny) / first 8 tokens
  reassemble.i, fusion.i     neck stages (tiny) / channel 0..4, every 4th pixel (Small)
  depth [1,H,W]              (tiny) / every 4th pixel (Small: depth_sub4)
  post_depth                 tiny only: HF post_process_depth_estimation to `target_size`
and a `tensors` list (official names and shapes) in `<name>.tensors.json`.
Also `preprocess.safetensors`: uint8 images and DPTImageProcessor pixel_values (PIL bicubic).
"""
import json
import os
import sys

import numpy as np
import torch
from safetensors.numpy import save_file
from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config
from transformers import DPTImageProcessor

sys.path.insert(0, os.path.dirname(__file__))
import synthetic  # noqa: E402

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "depth")
SEED = 20241214


def tiny_config(out_indices, depth_type, image_size=70, layers=6):
    bb = Dinov2Config(
        image_size=image_size, patch_size=14, hidden_size=32, num_hidden_layers=layers,
        num_attention_heads=2, mlp_ratio=4, hidden_act="gelu", layer_norm_eps=1e-6,
        layerscale_value=1.0, qkv_bias=True, out_indices=out_indices, apply_layernorm=True,
        reshape_hidden_states=False,
    )
    return DepthAnythingConfig(
        backbone_config=bb, patch_size=14, reassemble_hidden_size=32,
        reassemble_factors=[4, 2, 1, 0.5], neck_hidden_sizes=[8, 16, 32, 32],
        fusion_hidden_size=16, head_hidden_size=8, depth_estimation_type=depth_type,
        max_depth=20 if depth_type == "metric" else 1,
    )


def small_config():
    bb = Dinov2Config(
        image_size=518, patch_size=14, hidden_size=384, num_hidden_layers=12,
        num_attention_heads=6, mlp_ratio=4, layerscale_value=1.0, out_indices=[3, 6, 9, 12],
        apply_layernorm=True, reshape_hidden_states=False,
    )
    return DepthAnythingConfig(
        backbone_config=bb, reassemble_hidden_size=384, neck_hidden_sizes=[48, 96, 192, 384],
        fusion_hidden_size=64, head_hidden_size=32, depth_estimation_type="relative",
    )


def fill(model):
    names = []
    with torch.no_grad():
        for name, p in model.state_dict().items():
            p.copy_(torch.from_numpy(synthetic.values(name, tuple(p.shape), SEED)))
            names.append([name, list(p.shape)])
    return names


def stages(model, pixel_values):
    """The forward pass of DepthAnythingForDepthEstimation, keeping each stage."""
    out = {}
    _, _, h, w = pixel_values.shape
    ph, pw = h // 14, w // 14
    bb = model.backbone
    emb = bb.embeddings(pixel_values)
    out["embeddings"] = emb
    feats = bb(pixel_values).feature_maps
    for i, f in enumerate(feats):
        out[f"feature_maps.{i}"] = f
    re = model.neck.reassemble_stage(list(feats), ph, pw)
    for i, r in enumerate(re):
        out[f"reassemble.{i}"] = r
    convs = [model.neck.convs[i](r) for i, r in enumerate(re)]
    fused = model.neck.fusion_stage(convs)
    for i, f in enumerate(fused):
        out[f"fusion.{i}"] = f
    depth = model.head(fused, ph, pw)
    out["depth"] = depth
    full = model(pixel_values).predicted_depth
    assert torch.equal(full, depth), "stage-wise forward differs from model()"
    return out


def save(name, config, model_names, tensors):
    config.to_json_file(os.path.join(OUT, f"{name}.config.json"))
    with open(os.path.join(OUT, f"{name}.tensors.json"), "w") as f:
        json.dump(model_names, f)
    save_file(
        {k: np.ascontiguousarray(v.detach().numpy().astype(np.float32)) for k, v in tensors.items()},
        os.path.join(OUT, f"{name}.safetensors"),
    )


def tiny_case(name, config, size, target_size):
    torch.manual_seed(0)
    model = DepthAnythingForDepthEstimation(config).eval()
    names = fill(model)
    h, w = size
    pixel = torch.from_numpy(
        (np.float32(2.0) * synthetic.uniform("pixel_values", SEED, 3 * h * w)).reshape(1, 3, h, w)
    )
    with torch.no_grad():
        t = stages(model, pixel)
        post = torch.nn.functional.interpolate(
            t["depth"].unsqueeze(1), size=target_size, mode="bicubic", align_corners=False
        ).squeeze(1)
    t["pixel_values"] = pixel
    t["post_depth"] = post
    save(name, config, names, t)
    print(name, {k: tuple(v.shape) for k, v in t.items()})


def small_case(name, size):
    torch.manual_seed(0)
    config = small_config()
    model = DepthAnythingForDepthEstimation(config).eval()
    names = fill(model)
    n_params = sum(p.numel() for p in model.parameters())
    h, w = size
    pixel = torch.from_numpy(
        (np.float32(2.0) * synthetic.uniform("pixel_values", SEED, 3 * h * w)).reshape(1, 3, h, w)
    )
    with torch.no_grad():
        t = stages(model, pixel)
    keep = {"depth_sub4": t["depth"][:, ::4, ::4].contiguous(),
            "embeddings_head": t["embeddings"][:, :8].contiguous()}
    for k, v in t.items():
        if k.startswith("feature_maps"):
            keep[k + "_head"] = v[:, :8].contiguous()
        if k.startswith("reassemble") or k.startswith("fusion"):
            keep[k + "_sub4"] = v[:, :4, ::4, ::4].contiguous()
    save(name, config, names, keep)
    print(name, n_params, "parameters", {k: tuple(v.shape) for k, v in keep.items()})


def preprocess_case():
    """DPTImageProcessor (the PIL path) as Depth-Anything-V2-Small-hf configures it, but with
    a small target so the fixture stays small: down- and up-sampling, both aspect rules."""
    t = {}
    for i, (h, w, target) in enumerate([(75, 100, 56), (30, 44, 70), (48, 64, 42)]):
        img = (synthetic.uniform(f"image{i}", SEED, h * w * 3).reshape(h, w, 3) * 127.5 + 127.5)
        img = np.clip(np.round(img), 0, 255).astype(np.uint8)
        # A smooth ramp on top of the noise so resampling weights matter.
        ramp = (np.arange(w)[None, :, None] * 3 + np.arange(h)[:, None, None] * 2) % 256
        img = ((img.astype(np.int32) // 2 + ramp // 2) % 256).astype(np.uint8)
        proc = DPTImageProcessor(
            do_resize=True, size={"height": target, "width": target}, keep_aspect_ratio=True,
            ensure_multiple_of=14, resample=3, do_rescale=True, rescale_factor=1 / 255,
            do_normalize=True, image_mean=[0.485, 0.456, 0.406], image_std=[0.229, 0.224, 0.225],
            do_pad=False,
        )
        pv = proc(images=img, return_tensors="np")["pixel_values"]
        t[f"image.{i}"] = img.astype(np.float32)
        t[f"target.{i}"] = np.array([target], dtype=np.float32)
        t[f"pixel_values.{i}"] = pv.astype(np.float32)
        print("preprocess", i, img.shape, "->", pv.shape)
    save_file(t, os.path.join(OUT, "preprocess.safetensors"))


def main():
    os.makedirs(OUT, exist_ok=True)
    torch.set_num_threads(2)
    tiny_case("tiny_v2_relative_70x70", tiny_config([2, 4, 5, 6], "relative"), (70, 70), (61, 73))
    tiny_case("tiny_v1_metric_98x126", tiny_config([3, 4, 5, 6], "metric"), (98, 126), (100, 130))
    tiny_case("tiny_v2_metric_56x84", tiny_config([2, 4, 5, 6], "metric"), (56, 84), (50, 75))
    tiny_case("tiny_v1_relative_84x84", tiny_config([3, 4, 5, 6], "relative"), (84, 84), (84, 84))
    preprocess_case()
    small_case("small_v2_518x518", (518, 518))
    small_case("small_v2_518x686", (518, 686))


if __name__ == "__main__":
    main()
