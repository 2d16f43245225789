#!/usr/bin/env python3
"""Writes the pyramidal Lucas-Kanade and Shi-Tomasi parity fixtures in tests/fixtures/klt/.

The reference is OpenCV's CPU code as shipped in the PyPI wheel opencv-python-headless==5.0.0.93
(OpenCV 5.0.0, x86-64; modules/video/src/lkpyramid.cpp, modules/features/src/featureselect.cpp,
modules/imgproc/src/corner.cpp, pyramids.cpp, color_rgb). Everything is deterministic: no
random numbers, the inputs are committed PNGs, OpenCV's tracker treats each point on its own
(the thread count does not change the result), and the files are written with a sorted header
(save_sorted), so a rerun reproduces them byte for byte. Generate on x86-64 only: on ARM the
tracker takes its NEON path (different accumulation) or a HAL (KleidiCV), not the SSE path.

Pinned: opencv-python-headless 5.0.0.93, numpy 2.4.6, safetensors 0.8.0
(tools/requirements-klt.txt).

    python3.11 -m venv /work/venv-klt
    /work/venv-klt/bin/pip install -r tools/requirements-klt.txt
    /work/venv-klt/bin/python tools/klt_fixtures.py             # from the committed PNGs
    /work/venv-klt/bin/python tools/klt_fixtures.py --render target/release/splatting-tapir
                                                                # re-render the PNGs first

Input frames. `splatting-tapir synth --scene S --frames N --width 160 --height 120 --out D`
(the project's deterministic ray caster), then its first three rgb/ frames (timestamps
1.000000, 1.033333, 1.066667) copied to tests/fixtures/klt/<scene>/frame_0.png .. frame_2.png
(8-bit RGB). N sets the speed of the camera, whose path spans the whole sequence; SCENES below
gives N per scene, picked so that the motion is a few pixels per frame (at N = 6 the orbit
turns 72 degrees a frame and OpenCV's own tracks are mostly wrong: median forward-backward
error 22 px). textureless-room is there for the minimum-eigenvalue rejections (status 0 on
flat walls), which the two textured scenes never trigger.

Conventions:
  * Images are row-major [H, W] (H = 120, W = 160); grey frame t is grey[t].
  * Points are (x, y) float32 in OpenCV's pixel convention: pixel centres at integer
    coordinates, (0, 0) is the centre of the top-left pixel, x to the right, y down; the image
    covers [-0.5, W-0.5] x [-0.5, H-0.5].
  * status is uint8 0/1. err is float32; where status is 0 OpenCV leaves err unwritten (it is
    whatever the output buffer held, or 0 when the window test at level 0 failed): this script
    stores 0 there. Positions with status 0 are what OpenCV returned (deterministic, but
    meaningless): compare positions and err only where status is 1.
  * Scalar settings are strings in the safetensors metadata.

Tensors of tests/fixtures/klt/<scene>.safetensors (M = number of corners, G = 100):
  grey [3,H,W] uint8        cv2.cvtColor(rgb, COLOR_RGB2GRAY) of frames 0, 1, 2. OpenCV 5's 8-bit
                            conversion is 15-bit fixed point, rounded half up:
                            Y = (9798 R + 19235 G + 3735 B + 16384) >> 15 (0.299/0.587/0.114
                            times 2^15, the weights summing to 32768), equal to cv2 on all 2^24
                            colours. OpenCV 4's 14-bit (4899, 9617, 1868, +8192 >> 14) differs
                            by 1 on ~0.3% of colours. Checked on every frame here.
  min_eig [H,W] float32     cv2.cornerMinEigenVal(grey0, blockSize=3, ksize=3) (BORDER_REFLECT_101):
                            Sobel 3x3 dx, dy in float32 scaled by 1/(4*3*255); a = 0.5*box3(dx^2),
                            b = box3(dx*dy), c = 0.5*box3(dy^2) (unnormalised 3x3 box sums,
                            reflect-101); min_eig = (a+c) - sqrt((a-c)^2 + b^2).
  corners [M,2] float32     cv2.goodFeaturesToTrack(grey0, maxCorners=200, qualityLevel=0.01,
                            minDistance=5, blockSize=3): integer pixel positions, best first.
  corners_quality [M] f32   min_eig at each corner (cv2.goodFeaturesToTrackWithQuality).
  pyr_level0..pyr_levelL    cv2.buildOpticalFlowPyramid(grey0, (21,21), maxLevel=3,
    uint8 [h_l,w_l]         withDerivatives=False) levels, UNPADDED. OpenCV allocates each level
                            with winSize (21) pixels of BORDER_REFLECT_101 padding on every side
                            and returns ROI headers; the Python binding hands back the ROI only
                            (contiguous copies), so there is nothing to crop (shapes are checked).
                            Only L+1 levels exist: building stops once the NEXT level would be
                            <= winSize in width or height, so 160x120 gives levels 120x160,
                            60x80, 30x40 (metadata max_level_used = 2, not 3).
  pyrdown [60,80] uint8     cv2.pyrDown(grey0) = pyr_level1: 5x5 kernel (1 4 6 4 1)^2 / 256,
                            BORDER_REFLECT_101, (sum + 128) >> 8, output ((W+1)/2, (H+1)/2).
  scharr_dx, scharr_dy      cv2.Scharr(grey0, CV_16S, 1, 0) / (0, 1), BORDER_REFLECT_101, unscaled
    int16 [H,W]             (3 10 3 smoothing x (-1 0 1) difference). Checked equal to the
                            derivative the tracker uses (buildOpticalFlowPyramid withDerivatives).
  corners_01_pts [M,2], corners_01_status [M] u8, corners_01_err [M] f32
                            cv2.calcOpticalFlowPyrLK(grey0, grey1, corners, None, winSize=(21,21),
                            maxLevel=3, criteria=(EPS|COUNT, 30, 0.01), minEigThreshold=1e-4)
  corners_01_mineig [M] f32 the same call with flags=OPTFLOW_LK_GET_MIN_EIGENVALS: err is then
                            the level-0 minimum eigenvalue of the tracker's own structure tensor
                            at the start point, (A11+A22-sqrt((A11-A22)^2+4 A12^2))/(2*21*21),
                            A = sum over the window of (Ix^2, Ix Iy, Iy^2) * 2^-20; written for
                            every point (also status 0), 0 where the start-window test failed.
                            Positions and status are identical to corners_01 (checked).
  corners_12_pts/_status/_err
                            grey1 -> grey2 from corners_01_pts (ALL of them, status 0 included)
  corners_10_pts/_status/_err
                            backward grey1 -> grey0 from corners_01_pts (forward-backward check:
                            |corners_10_pts - corners| where corners_01_status & corners_10_status)
  grid [G,2] float32        query set: a 10x10 grid x = 1.5 + 17.333 i, y = 1.5 + 12.889 j
                            (i, j = 0..9, row-major, index j*10 + i); its first and last rows and
                            columns lie 1.5 px from the image edge. Three grid points are moved
                            outside the image: index 0 -> (-3.25, 1.5) (outside, but inside
                            OpenCV's window tolerance, see below), 9 -> (172, 1.5) and
                            90 -> (-12, 117.5) (rejected by the window test: status 0, err 0).
  grid_kind [G] uint8       0 interior, 1 within 3 px of the border, 2 outside the image
  grid_01_*, grid_01_mineig, grid_12_*, grid_10_*
                            the same passes for the grid (grid_12 starts from grid_01_pts).

Checks run before anything is written (asserts): the grey formula above; min_eig against a
float64 numpy version (relative to its maximum, < 1e-5; OpenCV's SIMD and scalar paths differ
by ~2e-7 of the maximum, so compare min_eig with a tolerance); goodFeaturesToTrack against a
Python version of its selection run on OpenCV's min_eig (exact; see gftt_ref: keep
min_eig > 0.01 * max, STRICTLY greater (THRESH_TOZERO), 3x3 local maxima with ties kept, the
1-pixel border skipped, sorted by value descending with equal values in DESCENDING raster
order, greedy minimum distance d^2 < 25 rejected on 5x5-pixel cells); pyramid levels against
cv2.pyrDown and a numpy pyrDown (exact); Scharr against numpy and against the tracker's own
derivatives at every level (exact); and the 0->1 passes against lk_ref, a scalar port of the
tracker's fixed-point arithmetic with float64 sums (same status, positions within 1e-5 px,
same err). The output does not change with IPP off or one thread.

Facts about OpenCV 5.0.0's tracker that the fixtures pin down (lkpyramid.cpp):
  * Window test: with halfWin = (winSize-1)/2 = 10, a point p at a level is usable while
    floor(p - halfWin) lies in [-winSize, cols) x [-winSize, rows), i.e. x in [-11, cols+10):
    points up to ~10 px OUTSIDE the image keep status 1. Outside the image I and J read the
    reflect-101 padding; the derivative padding is ZERO (BORDER_CONSTANT).
  * The test runs for the start point at every level (at levels > 0 a failure only skips that
    level, keeping the scaled guess), for each iterate, and once more at level 0 for the err
    window; only level-0 failures clear status.
"""
import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile

import cv2
import numpy as np
from sorted_safetensors import save_sorted

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
OUT = os.path.join(ROOT, "tests", "fixtures", "klt")
WIDTH, HEIGHT = 160, 120
# scene -> --frames for `synth` (sets the camera speed; only frames 0..2 are used)
SCENES = {"textured-room": 12, "orbit": 60, "textureless-room": 24}

WIN = (21, 21)
MAX_LEVEL = 3
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
MIN_EIG = 1e-4
GFTT = dict(maxCorners=200, qualityLevel=0.01, minDistance=5, blockSize=3)

def render(binary):
    for scene, frames in SCENES.items():
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([binary, "synth", "--scene", scene, "--frames", str(frames),
                            "--width", str(WIDTH), "--height", str(HEIGHT), "--out", tmp],
                           check=True)
            with open(os.path.join(tmp, "rgb.txt")) as f:
                names = [line.split()[1] for line in f if line.strip() and line[0] != "#"]
            os.makedirs(os.path.join(OUT, scene), exist_ok=True)
            for t in range(3):
                shutil.copyfile(os.path.join(tmp, names[t]),
                                os.path.join(OUT, scene, f"frame_{t}.png"))


def load_rgb(scene, t):
    bgr = cv2.imread(os.path.join(OUT, scene, f"frame_{t}.png"), cv2.IMREAD_COLOR)
    assert bgr is not None and bgr.shape == (HEIGHT, WIDTH, 3) and bgr.dtype == np.uint8
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------- numpy references (checks)

def r101(i, n):
    """BORDER_REFLECT_101 index (…, 2, 1 | 0, 1, …, n-1 | n-2, …)."""
    i = np.abs(i)
    return np.where(i >= n, 2 * n - 2 - i, i)


def grey_ref(rgb):
    r, g, b = (rgb[..., c].astype(np.int32) for c in range(3))
    return ((9798 * r + 19235 * g + 3735 * b + (1 << 14)) >> 15).astype(np.uint8)


def pyrdown_ref(src):
    h, w = src.shape
    k = np.array([1, 4, 6, 4, 1], np.int64)
    oh, ow = (h + 1) // 2, (w + 1) // 2
    rows = r101(2 * np.arange(oh)[:, None] + np.arange(-2, 3)[None], h)   # [oh,5]
    cols = r101(2 * np.arange(ow)[:, None] + np.arange(-2, 3)[None], w)   # [ow,5]
    s = src.astype(np.int64)[rows[:, :, None, None], cols[None, None, :, :]]  # [oh,5,ow,5]
    acc = np.einsum("aibj,i,j->ab", s, k, k)
    return ((acc + 128) >> 8).astype(np.uint8)


def conv3_ref(src, kx, ky):
    """sum_ij ky[i] kx[j] src[y+i-1, x+j-1], reflect-101, int64."""
    h, w = src.shape
    ys = r101(np.arange(h)[:, None] + np.arange(-1, 2)[None], h)
    xs = r101(np.arange(w)[:, None] + np.arange(-1, 2)[None], w)
    s = src.astype(np.int64)[ys[:, :, None, None], xs[None, None, :, :]]  # [h,3,w,3]
    return np.einsum("aibj,i,j->ab", s, np.array(ky, np.int64), np.array(kx, np.int64))


def min_eig_ref(grey):
    scale = 1.0 / (4 * 3 * 255)
    dx = conv3_ref(grey, [-1, 0, 1], [1, 2, 1]) * scale
    dy = conv3_ref(grey, [1, 2, 1], [-1, 0, 1]) * scale
    h, w = grey.shape
    ys = r101(np.arange(h)[:, None] + np.arange(-1, 2)[None], h)
    xs = r101(np.arange(w)[:, None] + np.arange(-1, 2)[None], w)

    def box(m):
        return m[ys[:, :, None, None], xs[None, None, :, :]].sum(axis=(1, 3))
    a, b, c = 0.5 * box(dx * dx), box(dx * dy), 0.5 * box(dy * dy)
    return (a + c) - np.sqrt((a - c) ** 2 + b * b)


def gftt_ref(eig, max_corners, quality, min_dist):
    """goodFeaturesToTrack's selection, from OpenCV's own eigenvalue map."""
    h, w = eig.shape
    e = np.where(eig > eig.max() * quality, eig, 0).astype(np.float32)  # THRESH_TOZERO: strict >
    pad = np.pad(e, 1, constant_values=-np.inf)
    dil = np.max([pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                  for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    cand = [(float(e[y, x]), y * w + x) for y in range(1, h - 1) for x in range(1, w - 1)
            if e[y, x] != 0 and e[y, x] == dil[y, x]]
    cand.sort(key=lambda t: (-t[0], -t[1]))  # value descending, ties: later pixel first
    cell = int(round(min_dist))
    gw, gh = (w + cell - 1) // cell, (h + cell - 1) // cell
    grid = [[] for _ in range(gw * gh)]
    out = []
    for _, idx in cand:
        y, x = divmod(idx, w)
        xc, yc = x // cell, y // cell
        good = True
        for yy in range(max(0, yc - 1), min(gh - 1, yc + 1) + 1):
            for xx in range(max(0, xc - 1), min(gw - 1, xc + 1) + 1):
                for (px, py) in grid[yy * gw + xx]:
                    if (x - px) ** 2 + (y - py) ** 2 < min_dist * min_dist:
                        good = False
        if good:
            grid[yc * gw + xc].append((x, y))
            out.append((x, y))
            if len(out) == max_corners:
                break
    return np.array(out, np.float32).reshape(-1, 2)


def lk_ref(prev_pyr, next_pyr, pts, win=21, iters=30, eps=0.01, min_eig=1e-4):
    """Scalar port of LKTrackerInvoker (x86 path) with float64 sums: checks the description in
    the module docstring. Returns next points, status, err and why status is 0."""
    f32 = np.float32
    half = f32((win - 1) * 0.5)
    W_BITS = 14
    eps2 = min(max(eps, 0.0), 10.0) ** 2
    n = len(pts)
    nxt = np.zeros((n, 2), f32)
    status = np.ones(n, np.uint8)
    err = np.zeros(n, f32)
    reason = np.zeros(n, np.uint8)  # why status is 0: 1 start window, 2 min eig, 3 iterate, 4 final
    max_level = len(prev_pyr) - 1

    def weights(a, b):
        one = f32(1)
        s = f32(1 << W_BITS)
        w00 = int(np.rint((one - a) * (one - b) * s))
        w01 = int(np.rint(a * (one - b) * s))
        w10 = int(np.rint((one - a) * b * s))
        return w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10

    def sample(img, x0, y0, w, shift):
        # img is padded by win; window top-left (x0, y0) in unpadded coordinates
        p = img[y0 + win:y0 + win + win + 1, x0 + win:x0 + win + win + 1].astype(np.int64)
        v = (p[:-1, :-1] * w[0] + p[:-1, 1:] * w[1] + p[1:, :-1] * w[2] + p[1:, 1:] * w[3])
        return (v + (1 << (shift - 1))) >> shift

    for level in range(max_level, -1, -1):
        I, J = prev_pyr[level], next_pyr[level]
        rows, cols = I.shape
        Ip = np.pad(I, win, mode="reflect")  # numpy 'reflect' == BORDER_REFLECT_101
        Jp = np.pad(J, win, mode="reflect")
        dx = np.pad(conv3_ref(I, [-1, 0, 1], [3, 10, 3]), win)  # zero padding
        dy = np.pad(conv3_ref(I, [3, 10, 3], [-1, 0, 1]), win)
        for k in range(n):
            prev = pts[k].astype(f32) * f32(1.0 / (1 << level))
            if level == max_level:
                nxt[k] = prev
            else:
                nxt[k] = nxt[k] * f32(2)
            p = prev - half
            ix, iy = int(np.floor(p[0])), int(np.floor(p[1]))
            if ix < -win or ix >= cols or iy < -win or iy >= rows:
                if level == 0:
                    status[k], err[k], reason[k] = 0, 0, 1
                continue
            w = weights(p[0] - f32(ix), p[1] - f32(iy))
            Iw = sample(Ip, ix, iy, w, W_BITS - 5)
            Ix = sample(dx, ix, iy, w, W_BITS)
            Iy = sample(dy, ix, iy, w, W_BITS)
            s = f32(1.0 / (1 << 20))
            A11 = f32(float((Ix * Ix).sum())) * s
            A12 = f32(float((Ix * Iy).sum())) * s
            A22 = f32(float((Iy * Iy).sum())) * s
            D = A11 * A22 - A12 * A12
            me = (A22 + A11 - np.sqrt((A11 - A22) ** 2 + f32(4) * A12 * A12)) / f32(2 * win * win)
            if me < min_eig or D < np.finfo(f32).eps:
                if level == 0:
                    status[k], reason[k] = 0, 2
                continue
            D = f32(1) / D
            q = nxt[k] - half
            prev_delta = None
            for j in range(iters):
                jx, jy = int(np.floor(q[0])), int(np.floor(q[1]))
                if jx < -win or jx >= cols or jy < -win or jy >= rows:
                    if level == 0:
                        status[k], reason[k] = 0, 3
                    break
                wj = weights(q[0] - f32(jx), q[1] - f32(jy))
                diff = sample(Jp, jx, jy, wj, W_BITS - 5) - Iw
                b1 = f32(float((diff * Ix).sum())) * s
                b2 = f32(float((diff * Iy).sum())) * s
                delta = np.array([(A12 * b2 - A22 * b1) * D, (A12 * b1 - A11 * b2) * D], f32)
                q = q + delta
                nxt[k] = q + half
                if float(delta[0]) ** 2 + float(delta[1]) ** 2 <= eps2:
                    break
                if (j > 0 and abs(delta[0] + prev_delta[0]) < 0.01
                        and abs(delta[1] + prev_delta[1]) < 0.01):
                    nxt[k] -= delta * f32(0.5)
                    break
                prev_delta = delta
            if status[k] and level == 0:
                q = nxt[k] - half
                jx, jy = int(np.floor(q[0])), int(np.floor(q[1]))
                if jx < -win or jx >= cols or jy < -win or jy >= rows:
                    status[k], reason[k] = 0, 4
                    continue
                wj = weights(q[0] - f32(jx), q[1] - f32(jy))
                diff = sample(Jp, jx, jy, wj, W_BITS - 5) - Iw
                err[k] = f32(float(np.abs(diff).sum())) / f32(32 * win * win)
    return nxt, status, err, reason


# ---------------------------------------------------------------- OpenCV passes

def lk(prev, nxt, pts, flags=0, raw=False):
    p, s, e = cv2.calcOpticalFlowPyrLK(prev, nxt, pts.reshape(-1, 1, 2).astype(np.float32), None,
                                       winSize=WIN, maxLevel=MAX_LEVEL, criteria=CRITERIA,
                                       flags=flags, minEigThreshold=MIN_EIG)
    p = p.reshape(-1, 2).astype(np.float32)
    s = s.reshape(-1).astype(np.uint8)
    e = e.reshape(-1).astype(np.float32)
    if not raw:  # flags 0: OpenCV leaves err unwritten for most status-0 points
        e = np.where(s == 1, e, 0).astype(np.float32)
    return p, s, e


def grid_queries():
    xs = np.float32(1.5) + np.arange(10, dtype=np.float32) * np.float32((WIDTH - 4) / 9)
    ys = np.float32(1.5) + np.arange(10, dtype=np.float32) * np.float32((HEIGHT - 4) / 9)
    g = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2).astype(np.float32)
    g[0] = (-3.25, 1.5)
    g[9] = (WIDTH + 12.0, 1.5)
    g[90] = (-12.0, HEIGHT - 2.5)
    x, y = g[:, 0], g[:, 1]
    outside = (x < -0.5) | (x > WIDTH - 0.5) | (y < -0.5) | (y > HEIGHT - 0.5)
    border = (x < 3) | (x > WIDTH - 1 - 3) | (y < 3) | (y > HEIGHT - 1 - 3)
    kind = np.where(outside, 2, np.where(border, 1, 0)).astype(np.uint8)
    return g, kind


def track_set(name, pts, grey, arrays, report, refcheck):
    p01, s01, e01 = lk(grey[0], grey[1], pts)
    q01, t01, m01 = lk(grey[0], grey[1], pts, flags=cv2.OPTFLOW_LK_GET_MIN_EIGENVALS, raw=True)
    assert np.array_equal(p01, q01) and np.array_equal(s01, t01)
    p12, s12, e12 = lk(grey[1], grey[2], p01)
    p10, s10, e10 = lk(grey[1], grey[0], p01)
    arrays.update({f"{name}_01_pts": p01, f"{name}_01_status": s01, f"{name}_01_err": e01,
                   f"{name}_01_mineig": m01,
                   f"{name}_12_pts": p12, f"{name}_12_status": s12, f"{name}_12_err": e12,
                   f"{name}_10_pts": p10, f"{name}_10_status": s10, f"{name}_10_err": e10})
    ok = (s01 == 1) & (s10 == 1)
    fb = np.linalg.norm(p10 - pts, axis=1)[ok]
    report[name] = {
        "n": len(pts),
        "status1": {"01": int(s01.sum()), "12": int(s12.sum()), "10": int(s10.sum()),
                    "01&12": int(((s01 == 1) & (s12 == 1)).sum()), "01&10": int(ok.sum())},
        "fb_median": float(np.median(fb)) if len(fb) else None,
        "fb_p99": float(np.percentile(fb, 99)) if len(fb) else None,
        "fb_max": float(fb.max()) if len(fb) else None,
        "motion_median": float(np.median(np.linalg.norm(p01 - pts, axis=1)[s01 == 1])),
        "mineig_below_threshold_01": int((m01 < MIN_EIG).sum()),
    }
    if refcheck:
        _, pyr0 = cv2.buildOpticalFlowPyramid(grey[0], WIN, MAX_LEVEL, withDerivatives=False)
        _, pyr1 = cv2.buildOpticalFlowPyramid(grey[1], WIN, MAX_LEVEL, withDerivatives=False)
        rp, rs, re, reason = lk_ref(list(pyr0), list(pyr1), pts)
        both = (rs == 1) & (s01 == 1)
        d = np.abs(rp - p01).max(axis=1)[both]
        report[name]["ref_check_01"] = {
            "status_mismatch": int((rs != s01).sum()),
            "pos_max_abs_diff": float(d.max()) if len(d) else 0.0,
            "pos_n_over_1e-3": int((d > 1e-3).sum()),
            "err_max_rel_diff": float((np.abs(re - e01) / np.maximum(e01, 1e-6))[both].max()),
            "status0_reasons": {r: int((reason == i).sum()) for i, r in enumerate(
                ["", "start window", "min eig/det", "iterate left", "final window"]) if i},
        }


def build(scene, refcheck):
    rgb = [load_rgb(scene, t) for t in range(3)]
    grey = [cv2.cvtColor(c, cv2.COLOR_RGB2GRAY) for c in rgb]
    for c, g in zip(rgb, grey):
        assert np.array_equal(g, grey_ref(c)), "cvtColor RGB2GRAY formula"
    g0 = grey[0]

    eig = cv2.cornerMinEigenVal(g0, blockSize=3, ksize=3)
    eref = min_eig_ref(g0)
    eig_rel = float(np.abs(eig - eref).max() / eref.max())
    assert eig_rel < 1e-5, eig_rel

    corners, quality = cv2.goodFeaturesToTrackWithQuality(g0, mask=None, **GFTT)
    corners = corners.reshape(-1, 2).astype(np.float32)
    quality = quality.reshape(-1).astype(np.float32)
    c2 = cv2.goodFeaturesToTrack(g0, **GFTT).reshape(-1, 2)
    assert np.array_equal(corners, c2)
    assert np.array_equal(corners, gftt_ref(eig, GFTT["maxCorners"], GFTT["qualityLevel"],
                                            GFTT["minDistance"])), "GFTT selection"
    assert np.array_equal(quality, eig[corners[:, 1].astype(int), corners[:, 0].astype(int)])

    nlev, pyr = cv2.buildOpticalFlowPyramid(g0, WIN, MAX_LEVEL, withDerivatives=False)
    assert len(pyr) == nlev + 1
    h, w = g0.shape
    assert np.array_equal(pyr[0], g0)
    for lv in range(1, nlev + 1):
        h, w = (h + 1) // 2, (w + 1) // 2
        assert pyr[lv].shape == (h, w), "levels are unpadded"
        assert np.array_equal(pyr[lv], cv2.pyrDown(pyr[lv - 1]))
        assert np.array_equal(pyr[lv], pyrdown_ref(pyr[lv - 1]))
    pd = cv2.pyrDown(g0)
    assert np.array_equal(pd, pyrdown_ref(g0))

    dx = cv2.Scharr(g0, cv2.CV_16S, 1, 0)
    dy = cv2.Scharr(g0, cv2.CV_16S, 0, 1)
    assert np.array_equal(dx, conv3_ref(g0, [-1, 0, 1], [3, 10, 3]))
    assert np.array_equal(dy, conv3_ref(g0, [3, 10, 3], [-1, 0, 1]))
    _, dpyr = cv2.buildOpticalFlowPyramid(g0, WIN, MAX_LEVEL, withDerivatives=True)
    for lv in range(nlev + 1):
        d = dpyr[2 * lv + 1]
        assert np.array_equal(d[..., 0], cv2.Scharr(pyr[lv], cv2.CV_16S, 1, 0))
        assert np.array_equal(d[..., 1], cv2.Scharr(pyr[lv], cv2.CV_16S, 0, 1))

    arrays = {"grey": np.stack(grey), "min_eig": eig.astype(np.float32), "corners": corners,
              "corners_quality": quality, "pyrdown": pd, "scharr_dx": dx, "scharr_dy": dy}
    for lv in range(nlev + 1):
        arrays[f"pyr_level{lv}"] = pyr[lv]
    report = {"scene": scene, "corners": len(corners), "max_level_used": nlev,
              "min_eig_rel_diff_vs_f64": eig_rel}
    track_set("corners", corners, grey, arrays, report, refcheck)
    g, kind = grid_queries()
    arrays["grid"], arrays["grid_kind"] = g, kind
    track_set("grid", g, grey, arrays, report, refcheck)

    meta = {
        "opencv_version": cv2.__version__, "opencv_python_headless": "5.0.0.93",
        "numpy_version": np.__version__, "machine": platform.machine(),
        "scene": scene, "render": f"splatting-tapir synth --scene {scene} --frames "
                                  f"{SCENES[scene]} --width {WIDTH} --height {HEIGHT}",
        "frames": "rgb frames 0,1,2 (timestamps 1.000000 1.033333 1.066667) = "
                  "tests/fixtures/klt/" + scene + "/frame_{0,1,2}.png",
        "width": str(WIDTH), "height": str(HEIGHT),
        "grey": "cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)",
        "win_size": f"{WIN[0]},{WIN[1]}", "max_level": str(MAX_LEVEL),
        "max_level_used": str(nlev),
        "criteria": "TERM_CRITERIA_EPS|TERM_CRITERIA_COUNT,30,0.01",
        "min_eig_threshold": "1e-4", "flags": "0",
        "gftt": "maxCorners=200,qualityLevel=0.01,minDistance=5,blockSize=3,gradientSize=3,"
                "useHarrisDetector=False",
        "corner_min_eig": "blockSize=3,ksize=3,borderType=BORDER_REFLECT_101",
        "pyramid": "buildOpticalFlowPyramid(grey0,winSize=(21,21),maxLevel=3,"
                   "withDerivatives=False), unpadded",
        "scharr": "cv2.Scharr(grey0,cv2.CV_16S,dx,dy), BORDER_REFLECT_101",
        "coordinates": "x,y; pixel centres at integers, (0,0) = centre of the top-left pixel",
        "err": "flags 0: sum|J-I|/(32*21*21) at level 0; 0 where status is 0 (set here)",
    }
    return arrays, meta, report


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--render", metavar="BIN", help="re-render the PNG frames with this "
                    "splatting-tapir binary first")
    ap.add_argument("--no-refcheck", action="store_true",
                    help="skip the check against the scalar port of the tracker (lk_ref)")
    args = ap.parse_args()
    if platform.machine() not in ("x86_64", "AMD64"):
        sys.exit("generate on x86-64 (other wheels use a different LK implementation)")
    if args.render:
        render(args.render)
    reports = []
    for scene in SCENES:
        arrays, meta, report = build(scene, not args.no_refcheck)
        path = os.path.join(OUT, f"{scene}.safetensors")
        save_sorted(arrays, path, meta)
        report["bytes"] = os.path.getsize(path)
        reports.append(report)
        print(json.dumps(report, indent=1), flush=True)


if __name__ == "__main__":
    main()
