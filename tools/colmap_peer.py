#!/usr/bin/env python3
"""The classical peer of the pose benchmark: COLMAP (through pycolmap) on a
TUM-layout synthetic sequence written by `splatting-tapir synth`. SIFT
extraction, exhaustive matching and incremental mapping, on the CPU, with the
sequence's KNOWN intrinsics (one PINHOLE camera from calibration.txt, or
OPENCV / FULL_OPENCV for a distorted lens, kept fixed: no focal length, principal point or extra parameter refinement). Each
step is timed with time.perf_counter. The largest reconstruction's poses are
written, camera to world, as a TUM trajectory (timestamps from rgb.txt by image
name) to <out>/colmap_trajectory.txt, then scored with the project's own
`eval` (Sim(3) alignment: ATE, and RPE over 1 and --delta frames), and the
ground-truth path length is printed so the ATE can be read as % of path:

    splatting-tapir synth --scene textured-room --frames 60 --out target/colmap-peer/textured-room
    /work/venv-colmap/bin/python tools/colmap_peer.py target/colmap-peer/textured-room \
        [--out DIR] [--bin target/release/splatting-tapir] [--threads N] [--delta 10]

<out> defaults to the sequence folder; the COLMAP database and sparse model go
to <out>/colmap/ (rewritten on every run; a colmap/ folder
this tool did not make is refused, not deleted). Mapping uses random_seed 0.

Pinned by tools/requirements-colmap.txt (pycolmap 4.2.1, the CPU wheel from
PyPI; COLMAP 4.2.1). Threads: all cores unless --threads, printed.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pycolmap


MARKER = "written-by-colmap-tools"


def fresh_work(work: Path) -> None:
    """Empties `work` for a new mapping, but only a folder these tools made
    (it holds MARKER): anything else there is the user's and is refused."""
    if work.exists():
        if not (work / MARKER).exists():
            sys.exit(f"{work}: exists and was not made by this tool; give another folder")
        shutil.rmtree(work)
    (work / "sparse").mkdir(parents=True)
    (work / MARKER).write_text("COLMAP database and models; rewritten on every run\n")


def map_images(images: Path, names: list[str], work: Path, threads: int,
               reader: "pycolmap.ImageReaderOptions", refine: bool):
    """SIFT on the CPU, exhaustive matching and incremental mapping (seed 0)
    of `names` in `images`, one camera for all, into `work`; the intrinsics
    refined or kept as `reader` gives them. Returns the reconstructions and
    the seconds of each step."""
    fresh_work(work)
    db = work / "database.db"
    extract = pycolmap.FeatureExtractionOptions()
    extract.num_threads = threads
    extract.use_gpu = False
    t0 = time.perf_counter()
    pycolmap.extract_features(db, images, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              reader_options=reader, extraction_options=extract, device=pycolmap.Device.cpu)
    t_extract = time.perf_counter() - t0
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = threads
    match.use_gpu = False
    t0 = time.perf_counter()
    pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
    t_match = time.perf_counter() - t0
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = threads
    opts.random_seed = 0
    opts.ba_use_gpu = False
    opts.mapper.num_threads = threads
    opts.mapper.random_seed = 0
    if not refine:
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        opts.mapper.abs_pose_refine_focal_length = False
        opts.mapper.abs_pose_refine_extra_params = False
    t0 = time.perf_counter()
    recs = pycolmap.incremental_mapping(db, images, work / "sparse", options=opts)
    return recs, t_extract, t_match, time.perf_counter() - t0


def read_calibration(path: Path) -> tuple[float, float, float, float, list[float]]:
    """fx, fy, cx, cy and OpenCV's k1 k2 p1 p2 k3 (zeros where absent)."""
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            vals = [float(v) for v in line.split()]
            dist = (vals[4:] + [0.0] * 5)[:5]
            return vals[0], vals[1], vals[2], vals[3], dist
    sys.exit(f"{path}: no calibration line")


def read_rgb_list(path: Path) -> dict[str, str]:
    """Image name (relative to rgb/) -> timestamp string, as rgb.txt writes it."""
    stamps = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            stamp, rel = line.split()[:2]
            stamps[Path(rel).name] = stamp
    return stamps


def path_length(gt: Path) -> float:
    rows = [l.split() for l in gt.read_text().splitlines() if l.strip() and not l.startswith("#")]
    t = np.array([[float(v) for v in r[1:4]] for r in sorted(rows, key=lambda r: float(r[0]))])
    return float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum())


def run_eval(binary: str, gt: Path, est: Path, delta: int, tag: str) -> dict:
    report = est.with_name(f"{est.stem}.{tag}.eval.json")
    cmd = [binary, "eval", "--gt", str(gt), "--est", str(est), "--align", "sim3",
           "--delta", str(delta), "--json", str(report),
           "--plot", str(est.with_name(f"{est.stem}.{tag}.eval.png"))]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        print(res.stdout + res.stderr)
        sys.exit(f"eval failed: {' '.join(cmd)}")
    print(res.stdout.rstrip())
    return json.loads(report.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seq", type=Path, help="TUM-layout folder (rgb/, rgb.txt, calibration.txt, groundtruth.txt)")
    ap.add_argument("--out", type=Path, help="output folder (default: the sequence folder)")
    ap.add_argument("--bin", default="target/release/splatting-tapir", help="the project's binary, for eval")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--delta", type=int, default=10, help="RPE frame distance (besides 1)")
    args = ap.parse_args()

    seq, out = args.seq, args.out or args.seq
    work = out / "colmap"
    fx, fy, cx, cy, dist = read_calibration(seq / "calibration.txt")
    # A distorted lens as COLMAP models it: OPENCV (k1 k2 p1 p2), or
    # FULL_OPENCV when k3 is set; the parameters are kept fixed too.
    if dist[4] != 0.0:
        model, extra = "FULL_OPENCV", dist + [0.0, 0.0, 0.0]
    elif any(dist):
        model, extra = "OPENCV", dist[:4]
    else:
        model, extra = "PINHOLE", []
    stamps = read_rgb_list(seq / "rgb.txt")
    names = sorted(stamps, key=lambda n: float(stamps[n]))
    threads = args.threads
    print(f"pycolmap {pycolmap.__version__} ({pycolmap.COLMAP_version}), CPU, {threads} threads; "
          f"{len(names)} images, {model} fx={fx} fy={fy} cx={cx} cy={cy} {extra} (fixed)")

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = model
    # calibration.txt is OpenCV's convention (the top-left pixel's centre at
    # (0, 0)); COLMAP puts it at (0.5, 0.5).
    reader.camera_params = ",".join(str(v) for v in [fx, fy, cx + 0.5, cy + 0.5] + extra)
    recs, t_extract, t_match, t_map = map_images(seq / "rgb", names, work, threads, reader, refine=False)
    total = t_extract + t_match + t_map
    timing = (f"extraction {t_extract:.2f} s, matching {t_match:.2f} s, mapping {t_map:.2f} s, "
              f"total {total:.2f} s ({threads} threads)")

    if not recs:
        print(f"mapping FAILED: no reconstruction; registered 0 / {len(names)}")
        print(timing)
        sys.exit(1)
    sizes = {k: r.num_reg_images() for k, r in recs.items()}
    best = max(sizes, key=sizes.get)
    rec = recs[best]
    cam = next(iter(rec.cameras.values()))
    print(f"{len(recs)} reconstruction(s), registered images {sizes}; largest: {sizes[best]} / {len(names)}, "
          f"{rec.num_points3D()} points, mean reprojection error {rec.compute_mean_reprojection_error():.3f} px, "
          f"camera {cam.model.name} {[round(float(p), 3) for p in cam.params]}")
    print(timing)

    rows = []
    for img in rec.images.values():
        if not img.has_pose:
            continue
        world_from_cam = img.cam_from_world().inverse()
        t = world_from_cam.translation
        q = world_from_cam.rotation.quat  # x y z w
        rows.append((float(stamps[img.name]), stamps[img.name], t, q))
    rows.sort(key=lambda r: r[0])
    traj = out / "colmap_trajectory.txt"
    with traj.open("w") as f:
        f.write(f"# COLMAP {pycolmap.__version__} incremental mapping, camera to world (arbitrary scale)\n")
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for _, stamp, t, q in rows:
            f.write(f"{stamp} " + " ".join(f"{v:.9f}" for v in (*t, *q)) + "\n")
    print(f"trajectory: {traj} ({len(rows)} poses)")

    gt = seq / "groundtruth.txt"
    length = path_length(gt)
    r1 = run_eval(args.bin, gt, traj, 1, "d1")
    rd = run_eval(args.bin, gt, traj, args.delta, f"d{args.delta}")
    ate = r1["ate_translation"]["rmse"]
    print(f"SUMMARY registered {sizes[best]} / {len(names)}; ATE rmse {ate:.4f} m over a "
          f"{length:.3f} m ground-truth path = {100 * ate / length:.2f} %; ATE rot rmse "
          f"{r1['ate_rotation_deg']['rmse']:.3f} deg; RPE(1) rot rmse {r1['rpe_rotation_deg']['rmse']:.3f} deg; "
          f"RPE({args.delta}) rot rmse {rd['rpe_rotation_deg']['rmse']:.3f} deg, trans rmse "
          f"{rd['rpe_translation']['rmse']:.4f} m ({rd['rpe_pairs']} pairs); {timing}")


if __name__ == "__main__":
    main()
