#!/usr/bin/env python3
"""Reads what `run` wrote with parsers this project did not write, and checks they agree with each
other and with `run`'s own trajectory: `sparse/0` through pycolmap (COLMAP's own reader),
`transforms.json` through Python's json, `trajectory.txt` (TUM) and `points.ply` by hand here.

Checks, for every posed frame:
- pycolmap reads the model; every image's file exists under `images/`, at its camera's size;
- COLMAP's camera centre and rotation equal the TUM trajectory's (camera-to-world) to 1e-9;
- the transforms.json frame of the same image, turned from OpenGL to OpenCV axes, is the same pose,
  and its intrinsics are COLMAP's camera's (the same pixel-centre convention);
- every COLMAP point projects into the images that observe it within 4 px (its stored keypoint),
  and the mean reprojection error pycolmap computes is below 2 px (the summary gives the count of
  observations: `run` writes them since 2026-12-24; older models have none);
- points.ply has as many vertices as the model has points.
Prints a summary line; exits 1 on the first disagreement.

Pinned as tools/requirements-colmap.txt (pycolmap 4.2.1):
    /work/venv-colmap/bin/python tools/check_run_outputs.py OUT
"""
import json
import os
import struct
import sys

import numpy as np
import pycolmap


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit(f"{path}: not a PNG")
    return struct.unpack(">II", head[16:24])


def quat_to_matrix(qx, qy, qz, qw):
    return pycolmap.Rotation3d(np.array([qx, qy, qz, qw])).matrix()


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def main(out):
    rec = pycolmap.Reconstruction(os.path.join(out, "sparse", "0"))
    traj = {}
    with open(os.path.join(out, "trajectory.txt")) as f:
        rows = [l.split() for l in f if l.strip() and not l.startswith("#")]
    with open(os.path.join(out, "transforms.json")) as f:
        transforms = json.load(f)
    frames = {os.path.basename(fr["file_path"]): fr for fr in transforms["frames"]}
    images = sorted(rec.images.values(), key=lambda i: i.name)
    if len(rows) != len(images):
        fail(f"{len(rows)} trajectory rows for {len(images)} COLMAP images")
    worst_pose = worst_ns = 0.0
    for img, row in zip(images, rows):
        path = os.path.join(out, "images", img.name)
        if not os.path.isfile(path):
            fail(f"{img.name}: named by images.txt, not in images/")
        cam = rec.cameras[img.camera_id]
        if png_size(path) != (cam.width, cam.height):
            fail(f"{img.name}: {png_size(path)} against its camera's {(cam.width, cam.height)}")
        w2c = img.cam_from_world()
        r_c2w = w2c.rotation.matrix().T
        centre = -r_c2w @ w2c.translation
        t = np.array([float(v) for v in row[1:4]])
        r = quat_to_matrix(*[float(v) for v in row[4:8]])
        worst_pose = max(worst_pose, np.abs(centre - t).max(), np.abs(r - r_c2w).max())
        fr = frames.get(img.name)
        if fr is None:
            fail(f"{img.name}: not in transforms.json")
        m = np.array(fr["transform_matrix"])
        r_gl, t_gl = m[:3, :3], m[:3, 3]
        r_cv = r_gl @ np.diag([1.0, -1.0, -1.0])
        worst_ns = max(worst_ns, np.abs(r_cv - r_c2w).max(), np.abs(t_gl - centre).max())
        k = cam.calibration_matrix()
        intr = fr if "fl_x" in fr else transforms
        got = [intr["fl_x"], intr["fl_y"], intr["cx"], intr["cy"]]
        want = [k[0, 0], k[1, 1], k[0, 2], k[1, 2]]
        if max(abs(a - b) for a, b in zip(got, want)) > 1e-9:
            fail(f"{img.name}: transforms.json intrinsics {got} against COLMAP's {want}")
    if worst_pose > 1e-9:
        fail(f"COLMAP poses and trajectory.txt differ by {worst_pose:.3e}")
    if worst_ns > 1e-9:
        fail(f"COLMAP poses and transforms.json differ by {worst_ns:.3e}")
    worst_px = 0.0
    for pid, p in rec.points3D.items():
        for e in p.track.elements:
            img = rec.images[e.image_id]
            proj = img.project_point(p.xyz)
            if proj is None:
                fail(f"point {pid} is behind image {img.name}, which observes it")
            worst_px = max(worst_px, float(np.linalg.norm(proj - img.points2D[e.point2D_idx].xy)))
    if worst_px > 4.0:
        fail(f"a point reprojects {worst_px:.2f} px from its keypoint")
    observations = rec.compute_num_observations()
    mean = rec.compute_mean_reprojection_error()
    if mean > 2.0:
        fail(f"mean reprojection error {mean:.3f} px")
    with open(os.path.join(out, "points.ply"), "rb") as f:
        header = f.read(4096).split(b"end_header")[0].decode("ascii", "replace")
    vertices = int(next(l.split()[2] for l in header.splitlines() if l.startswith("element vertex")))
    if vertices != rec.num_points3D():
        fail(f"points.ply has {vertices} vertices, the model {rec.num_points3D()} points")
    print(
        f"ok: {len(images)} images, {rec.num_points3D()} points; poses agree to {worst_pose:.1e} "
        f"(trajectory.txt) and {worst_ns:.1e} (transforms.json); {observations} observations, worst "
        f"reprojection {worst_px:.3f} px, mean {mean:.3f} px (pycolmap {pycolmap.__version__})"
    )


if __name__ == "__main__":
    main(sys.argv[1])
