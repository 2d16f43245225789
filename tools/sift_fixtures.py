#!/usr/bin/env python3
"""Writes the SIFT parity fixture tests/fixtures/sift/dead_leaves.safetensors.

The reference is OpenCV's CPU SIFT as shipped in the PyPI wheel opencv-python-headless==5.0.0.93
(OpenCV 5.0.0, x86-64; modules/features/src/sift.dispatch.cpp and sift.simd.hpp),
cv2.SIFT_create() with its defaults (3 layers an octave, contrast 0.04, edge 10, sigma 1.6,
the image doubled first), run on a grey image this script draws: a "dead leaves" picture
(discs of random grey, radius and place, later ones on top: edges and blobs at every scale,
what SIFT is built for), 192 x 144, from numpy's PCG64 with seed 7. Deterministic: a rerun
writes the same bytes (save_sorted: sorted header, tensors in name order).

Pinned: opencv-python-headless 5.0.0.93, numpy 2.4.6, safetensors 0.8.0
(tools/requirements-klt.txt, the KLT fixtures' venv).

    /work/venv-klt/bin/python tools/sift_fixtures.py

Tensors:
  * image: uint8 [H, W], the grey picture (the test makes an RGB image with r = g = b, whose
    grey is the same value).
  * keypoints: float32 [K, 4] = (x, y, size, angle) as OpenCV returns them: pixel centres at
    integers, size the diameter (2 sigma) in input pixels, angle in degrees measured
    clockwise (OpenCV's 360 - the counter-clockwise angle of the gradient, y up).
  * response: float32 [K], OpenCV's |DoG| at the refined extremum.
  * descriptors: float32 [K, 128], OpenCV's (unit vector times 512, clamped at 0.2 of the
    norm before, saturated to 255 after; orientation bins counter-clockwise from the angle).
"""
from pathlib import Path

import cv2
import numpy as np
from sorted_safetensors import save_sorted

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "sift"
W, H = 192, 144


def dead_leaves(seed=7, discs=600):
    rng = np.random.default_rng(seed)
    img = np.full((H, W), 128.0)
    yy, xx = np.mgrid[0:H, 0:W]
    for _ in range(discs):
        r = 2.0 + 30.0 * rng.random() ** 3
        cx, cy = rng.random() * W, rng.random() * H
        g = 20.0 + 215.0 * rng.random()
        img[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = g
    # A little blur: a camera's, so edges are not one-pixel steps.
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def main():
    cv2.setNumThreads(1)
    img = dead_leaves()
    sift = cv2.SIFT_create()
    kps, desc = sift.detectAndCompute(img, None)
    kp = np.array([[k.pt[0], k.pt[1], k.size, k.angle] for k in kps], dtype=np.float32)
    resp = np.array([k.response for k in kps], dtype=np.float32)
    OUT.mkdir(parents=True, exist_ok=True)
    save_sorted(
        {"image": img, "keypoints": kp, "response": resp, "descriptors": desc.astype(np.float32)},
        OUT / "dead_leaves.safetensors",
        {"opencv": cv2.__version__, "generator": "tools/sift_fixtures.py", "seed": "7"},
    )
    print(f"{len(kps)} keypoints on {W}x{H} -> {OUT / 'dead_leaves.safetensors'}")


if __name__ == "__main__":
    main()
