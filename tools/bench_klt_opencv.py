#!/usr/bin/env python3
"""The OpenCV peer of `cargo bench --bench klt`: calcOpticalFlowPyrLK on the
same synthetic frames and corners, with the same settings (21x21 window,
maxLevel 3, 30 iterations or eps 0.01, minEigThreshold 1e-4) and the same
forward-backward check (1 px, a lost point stays lost), frame pair by frame
pair, timed after loading the frames. Run it right after the bench, on the
same machine:

    /work/venv-klt/bin/python tools/bench_klt_opencv.py target/klt-bench

Pinned by tools/requirements-klt.txt (opencv-python-headless 5.0.0.93).
Threads: OpenCV's default (all cores), printed.
"""
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "target/klt-bench")
    names = sorted((root / "rgb").glob("*.png"), key=lambda p: float(p.stem))
    grey = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2GRAY) for p in names]
    pts = np.load(root / "corners.npy").astype(np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    args = dict(winSize=(21, 21), maxLevel=3, criteria=crit, minEigThreshold=1e-4)
    alive = np.ones(len(pts), bool)
    t0 = time.perf_counter()
    for a, b in zip(grey, grey[1:]):
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **args)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, **args)
        fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
        alive &= (st.ravel() == 1) & (st2.ravel() == 1) & (fb <= 1.0)
        pts = np.where(alive[:, None, None], nxt, pts)
    seconds = time.perf_counter() - t0
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads: {len(grey)} frames, "
          f"{len(alive)} points, {seconds:.2f} s ({1e3 * seconds / (len(grey) - 1):.0f} ms per pair), "
          f"{alive.sum()} alive at the end")


if __name__ == "__main__":
    main()
