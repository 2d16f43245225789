#!/usr/bin/env python3
"""The classical peer on a REAL capture: a folder of frames with no ground
truth, posed by COLMAP (through pycolmap), against which the project's
`run --until poses` trajectory is scored.

Two references, chosen by --model:

  * --model DIR: a COLMAP model shipped with the capture (the poses its
    authors published); its images are matched to the frames by file name.
  * otherwise COLMAP is run here as a user would on unknown footage: SIFT on
    the CPU, exhaustive matching, incremental mapping, ONE shared
    SIMPLE_RADIAL camera whose focal length and distortion are refined
    (nothing is known about the lens). The focal length it finds is printed
    beside the project's.

Frames are taken in file-name order and stamped i / --fps, as `run` stamps a
folder of frames, so the two trajectories associate by timestamp. Both are
camera to world; `eval` aligns them by Sim(3) (the scale of both is
arbitrary) and the ATE is read as % of the reference's path length:

    splatting-tapir run FRAMES --out OUT --until poses --fps 10
    /work/venv-colmap/bin/python tools/colmap_real.py FRAMES --est OUT/trajectory.txt \
        --fps 10 [--model sparse/0] [--work DIR] [--bin target/release/splatting-tapir]

COLMAP's model of a run here is <work>/colmap/sparse/0: give it as --model
to score another run of ours on the same frames without mapping again.

Pinned by tools/requirements-colmap.txt (pycolmap 4.2.1, CPU wheel).
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pycolmap

from colmap_peer import map_images

IMAGE_EXT = {".png", ".jpg", ".jpeg"}


def frame_names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT)


def run_colmap(frames: Path, names: list[str], work: Path, threads: int) -> pycolmap.Reconstruction:
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    recs, t_extract, t_match, t_map = map_images(frames, names, work, threads, reader, refine=True)
    print(f"COLMAP: extraction {t_extract:.1f} s, matching {t_match:.1f} s, mapping {t_map:.1f} s "
          f"({threads} threads)")
    if not recs:
        sys.exit("COLMAP mapping FAILED: no reconstruction")
    return max(recs.values(), key=lambda r: r.num_reg_images())


def write_trajectory(rec: pycolmap.Reconstruction, names: list[str], fps: float, path: Path) -> int:
    index = {n: i for i, n in enumerate(names)}
    rows = []
    for img in rec.images.values():
        if not img.has_pose or img.name not in index:
            continue
        world_from_cam = img.cam_from_world().inverse()
        rows.append((index[img.name], world_from_cam.translation, world_from_cam.rotation.quat))
    rows.sort(key=lambda r: r[0])
    with path.open("w") as f:
        f.write("# COLMAP reference, camera to world (arbitrary scale)\n# timestamp tx ty tz qx qy qz qw\n")
        for i, t, q in rows:
            f.write(f"{i / fps:.6f} " + " ".join(f"{v:.9f}" for v in (*t, *q)) + "\n")
    return len(rows)


def path_length(traj: Path) -> float:
    rows = [l.split() for l in traj.read_text().splitlines() if l.strip() and not l.startswith("#")]
    t = np.array([[float(v) for v in r[1:4]] for r in sorted(rows, key=lambda r: float(r[0]))])
    return float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum())


def run_eval(binary: str, gt: Path, est: Path, delta: int, fps: float) -> dict:
    report = gt.with_name(f"ours.vs-colmap.d{delta}.json")
    cmd = [binary, "eval", "--gt", str(gt), "--est", str(est), "--align", "sim3", "--delta", str(delta),
           "--max-diff", str(0.25 / fps), "--json", str(report)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"eval failed: {' '.join(cmd)}\n{res.stdout}{res.stderr}")
    return json.loads(report.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("frames", type=Path, help="folder of frames (png/jpg), taken in name order")
    ap.add_argument("--est", type=Path, required=True, help="the project's trajectory.txt")
    ap.add_argument("--fps", type=float, default=30.0, help="as given to `run` (timestamps i / fps)")
    ap.add_argument("--model", type=Path, help="a COLMAP model shipped with the capture (else COLMAP runs here)")
    ap.add_argument("--work", type=Path, help="COLMAP's database and model, the reference trajectory and the "
                    "scores (default: target/colmap-real/<frames folder name>; never the run's output folder, "
                    "which `run` owns)")
    ap.add_argument("--bin", default="target/release/splatting-tapir")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--delta", type=int, default=10, help="RPE frame distance (besides 1)")
    args = ap.parse_args()

    work = args.work or Path("target/colmap-real") / args.frames.resolve().name
    work.mkdir(parents=True, exist_ok=True)
    names = frame_names(args.frames)
    print(f"pycolmap {pycolmap.__version__}; {len(names)} frames in {args.frames}")
    if args.model:
        rec = pycolmap.Reconstruction(args.model)
        source = f"shipped model {args.model}"
    else:
        rec = run_colmap(args.frames, names, work / "colmap", args.threads)
        source = "COLMAP run here (SIMPLE_RADIAL, refined)"
    cams = [c for c in rec.cameras.values()]
    focal = np.median([c.params[0] for c in cams])
    width = cams[0].width
    print(f"reference: {source}: {rec.num_reg_images()} of {len(names)} images posed, {rec.num_points3D()} "
          f"points, reprojection {rec.compute_mean_reprojection_error():.3f} px, {len(cams)} camera(s), "
          f"median focal {focal:.1f} px at width {width}")
    ref = work / "colmap_reference.txt"
    posed = write_trajectory(rec, names, args.fps, ref)
    length = path_length(ref)
    r1 = run_eval(args.bin, ref, args.est, 1, args.fps)
    rd = run_eval(args.bin, ref, args.est, args.delta, args.fps)
    ate = r1["ate_translation"]["rmse"]
    print(f"SUMMARY vs {source}: {r1['poses']} poses compared ({posed} in the reference); ATE rmse "
          f"{100 * ate / length:.3f} % of the reference path; ATE rot rmse {r1['ate_rotation_deg']['rmse']:.3f} deg; "
          f"RPE(1) rot {r1['rpe_rotation_deg']['rmse']:.3f} deg; RPE({args.delta}) rot "
          f"{rd['rpe_rotation_deg']['rmse']:.3f} deg")


if __name__ == "__main__":
    main()
