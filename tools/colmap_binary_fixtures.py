#!/usr/bin/env python3
"""Writes tests/fixtures/colmap/: COLMAP binary models written by COLMAP itself (pycolmap), each
beside the text model pycolmap writes for the same reconstruction, so the Rust binary reader is
checked against an independent writer and against the text reader on the same values.

- `models/bin/`, `models/txt/`: one camera of each model the reader knows (SIMPLE_PINHOLE,
  PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV with k4..k6 zero), one image per camera
  with seeded poses, keypoints with and without a 3D point, an image name with a space and a
  folder, and seeded points with tracks; also `expected.json` with the values as pycolmap reads
  them back (camera-to-world is left to the Rust side: these are COLMAP's own world-to-camera
  quaternions and translations).
- `fisheye/bin/`: one OPENCV_FISHEYE camera and its image, which the reader must refuse by name.

Pinned as tools/requirements-colmap.txt (pycolmap 4.2.1):
    python3.11 -m venv /work/venv-colmap
    /work/venv-colmap/bin/pip install -r tools/requirements-colmap.txt
    /work/venv-colmap/bin/python tools/colmap_binary_fixtures.py
"""
import json
import os
import shutil

import numpy as np
import pycolmap

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "colmap")
SEED = 28

CAMERAS = [
    ("SIMPLE_PINHOLE", [52.0, 31.5, 23.5]),
    ("PINHOLE", [50.25, 51.5, 32.0, 24.0]),
    ("SIMPLE_RADIAL", [60.0, 32.5, 24.25, -0.05]),
    ("RADIAL", [58.0, 31.0, 23.0, 0.02, -0.003]),
    ("OPENCV", [55.0, 56.0, 32.0, 24.0, -0.1, 0.01, 0.001, -0.002]),
    ("FULL_OPENCV", [57.0, 57.5, 31.75, 23.25, -0.08, 0.02, 0.0005, 0.0007, -0.004, 0.0, 0.0, 0.0]),
]


def rotation(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)  # xyzw, pycolmap's order


def build(rng, cameras, names, points=9):
    rec = pycolmap.Reconstruction()
    for i, (model, params) in enumerate(cameras):
        cam = pycolmap.Camera(model=model, width=64, height=48, params=params, camera_id=i + 1)
        rec.add_camera_with_trivial_rig(cam)
    for i, name in enumerate(names):
        # Ids not equal to their position, as after COLMAP drops images.
        image_id = 2 * i + 5
        xy = rng.uniform([0, 0], [64, 48], size=(7, 2))
        img = pycolmap.Image(
            name=name,
            points2D=pycolmap.Point2DList([pycolmap.Point2D(p) for p in xy]),
            camera_id=i % len(cameras) + 1,
            image_id=image_id,
        )
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation(rng)), rng.normal(size=3))
        rec.add_image_with_trivial_frame(img, pose)
    image_ids = sorted(rec.images.keys())
    for _ in range(points):
        xyz = rng.normal(size=3) * 2.0
        colour = rng.integers(0, 256, size=3).astype(np.uint8)
        pid = rec.add_point3D(xyz, pycolmap.Track(), colour)
        for image_id in rng.choice(image_ids, size=2, replace=False):
            img = rec.image(int(image_id))
            free = [k for k in range(img.num_points2D()) if not img.points2D[k].has_point3D()]
            rec.add_observation(pid, pycolmap.TrackElement(int(image_id), int(free[0])))
        rec.point3D(pid).error = float(rng.uniform(0.1, 1.5))
    return rec


def write(rec, folder, text):
    for kind in ["bin"] + (["txt"] if text else []):
        path = os.path.join(folder, kind)
        shutil.rmtree(path, ignore_errors=True)
        os.makedirs(path)
        (rec.write_binary if kind == "bin" else rec.write_text)(path)


def expected(rec):
    cams = {
        str(cid): {"model": c.model.name, "width": c.width, "height": c.height, "params": list(c.params)}
        for cid, c in rec.cameras.items()
    }
    images = []
    for iid in sorted(rec.images):
        img = rec.image(iid)
        pose = img.cam_from_world()
        images.append(
            {
                "id": iid,
                "camera_id": img.camera_id,
                "name": img.name,
                "qvec_wxyz": [float(pose.rotation.quat[3])] + [float(v) for v in pose.rotation.quat[:3]],
                "tvec": [float(v) for v in pose.translation],
                "points2d": [
                    [float(p.xy[0]), float(p.xy[1]), int(p.point3D_id) if p.has_point3D() else -1]
                    for p in img.points2D
                ],
            }
        )
    points = []
    for pid in sorted(rec.points3D):
        p = rec.point3D(pid)
        points.append(
            {
                "id": pid,
                "xyz": [float(v) for v in p.xyz],
                "color": [int(v) for v in p.color],
                "error": float(p.error),
                "track": [[e.image_id, e.point2D_idx] for e in p.track.elements],
            }
        )
    return {"pycolmap": pycolmap.__version__, "cameras": cams, "images": images, "points": points}


def main():
    rng = np.random.default_rng(SEED)
    names = ["0001.png", "left/0002.png", "frame 3.png", "0004.jpg", "0005.png", "0006.png"]
    rec = build(rng, CAMERAS, names)
    write(rec, os.path.join(OUT, "models"), text=True)
    with open(os.path.join(OUT, "models", "expected.json"), "w") as f:
        json.dump(expected(rec), f, indent=1)
    fish = build(rng, [("OPENCV_FISHEYE", [40.0, 40.0, 32.0, 24.0, 0.1, 0.01, 0.0, 0.0])], ["f.png", "g.png"], points=3)
    write(fish, os.path.join(OUT, "fisheye"), text=False)
    print(rec.summary())


if __name__ == "__main__":
    main()
