#!/usr/bin/env python3
"""OpenCV's Lucas-Kanade as the peer of `splatting-tapir track --method klt`,
on the same frames and the same queries, written in the same layout so
`splatting-tapir eval-tracks` scores both alike.

Reads `<tracks>/queries.npy` (N x 3 rows of (t, y, x), raster pixels: (0, 0)
is the top-left corner) and the frames of a TUM RGB-D folder (rgb.txt
order); tracks every query forwards and backwards from its frame, frame
pair by frame pair, with calcOpticalFlowPyrLK at OpenCV's defaults (21x21,
maxLevel 3, 30 iterations / eps 0.01, minEigThreshold 1e-4) and the same
forward-backward check (1 px); a lost point stays lost and keeps its last
position. Writes `<out>/tracks.npy` (N x T x 2, x then y, raster pixels),
`<out>/visible.npy` and a copy of the queries.

    /work/venv-klt/bin/python tools/klt_track_opencv.py DATASET TRACKS_DIR OUT_DIR

Pinned by tools/requirements-klt.txt (opencv-python-headless 5.0.0.93).
"""
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

CRIT = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
ARGS = dict(winSize=(21, 21), maxLevel=3, criteria=CRIT, minEigThreshold=1e-4)


def frames(dataset: Path):
    names = []
    for line in (dataset / "rgb.txt").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            names.append(line.split()[1])
    return [cv2.cvtColor(cv2.imread(str(dataset / n)), cv2.COLOR_BGR2GRAY) for n in names]


def step(a, b, pts, live):
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **ARGS)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, **ARGS)
    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
    ok = live & (st.ravel() == 1) & (st2.ravel() == 1) & (fb <= 1.0)
    return nxt.reshape(-1, 2), ok


def main() -> None:
    dataset, tracks_dir, out = (Path(p) for p in sys.argv[1:4])
    grey = frames(dataset)
    q = np.load(tracks_dir / "queries.npy")
    t_count = np.load(tracks_dir / "tracks.npy").shape[1]
    grey = grey[:t_count]
    n = len(q)
    qt = q[:, 0].astype(int)
    pos = np.zeros((n, t_count, 2), np.float32)
    vis = np.zeros((n, t_count), bool)
    # OpenCV's convention inside: pixel centres at integers.
    pos[np.arange(n), qt] = q[:, [2, 1]] - 0.5
    vis[np.arange(n), qt] = True
    for f in range(t_count - 1):
        live = (qt <= f) & vis[:, f]
        nxt, ok = step(grey[f], grey[f + 1], pos[:, f].reshape(-1, 1, 2).copy(), live)
        sel = qt <= f
        pos[sel, f + 1] = np.where(ok[sel, None], nxt[sel], pos[sel, f])
        vis[sel, f + 1] = ok[sel]
    for f in range(t_count - 1, 0, -1):
        live = (qt >= f) & vis[:, f]
        nxt, ok = step(grey[f], grey[f - 1], pos[:, f].reshape(-1, 1, 2).copy(), live)
        sel = qt >= f
        pos[sel, f - 1] = np.where(ok[sel, None], nxt[sel], pos[sel, f])
        vis[sel, f - 1] = ok[sel]
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "tracks.npy", pos + 0.5)
    np.save(out / "visible.npy", vis)
    shutil.copy(tracks_dir / "queries.npy", out / "queries.npy")
    print(f"OpenCV {cv2.__version__}: {n} queries over {t_count} frames, {vis.sum()} visible observations")


if __name__ == "__main__":
    main()
