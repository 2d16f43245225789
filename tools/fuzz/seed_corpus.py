#!/usr/bin/env python3
"""Seeds tools/fuzz/corpus/<target>/ from the committed test fixtures and a
few hand-built files (standard library only). Run once from the repository
root; the fuzzer then grows and minimises the corpora (`cargo fuzz cmin`)."""
import json
import os
import shutil
import struct

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CORPUS = os.path.join(ROOT, "tools", "fuzz", "corpus")
FIX = os.path.join(ROOT, "tests", "fixtures")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def npy(shape, values, descr="<f4"):
    header = "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }" % (
        descr,
        "".join(f"{s}, " for s in shape) if len(shape) == 1 else ", ".join(map(str, shape)),
    )
    pad = 64 - (10 + len(header) + 1) % 64
    header = header + " " * pad + "\n"
    fmt = {"<f4": "f", "|b1": "?"}[descr]
    body = struct.pack("<%d%s" % (len(values), fmt), *values)
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + body


def first_lines(path, n):
    with open(path, "rb") as f:
        return b"".join(f.readlines()[:n])


# npy: float32 of several ranks, a bool array.
put("npy", "f32_2x3", npy([2, 3], [0.0, 1.5, -2.0, 3.0, 4.0, 5.0]))
put("npy", "f32_4", npy([4], [1.0, 2.0, 3.0, 4.0]))
put("npy", "bool_2x2", npy([2, 2], [True, False, True, True], "|b1"))
# queries: N x 3 rows (t, y, x).
put("queries", "three", npy([3, 3], [0, 10, 12, 1, 20.5, 30.25, 2, 47, 63]))
put("queries", "bad_t", npy([1, 3], [0.5, 1, 1]))
# safetensors: the smallest committed fixtures.
for name in ["sh_0.safetensors", "isect_pinhole.safetensors"]:
    os.makedirs(os.path.join(CORPUS, "safetensors"), exist_ok=True)
    shutil.copy(os.path.join(FIX, "splat", name), os.path.join(CORPUS, "safetensors", name))
# splat PLY: INRIA's layout at degree 0 and 1, three splats.
def splat_ply(degree):
    rest = 3 * ((degree + 1) ** 2 - 1)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(rest)]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n"
    head += "".join(f"property float {n}\n" for n in names) + "end_header\n"
    body = b"".join(struct.pack("<%df" % len(names), *[0.1 * (i + k) for k in range(len(names))]) for i in range(3))
    return head.encode() + body
put("splat_ply", "inria_sh0.ply", splat_ply(0))
put("splat_ply", "inria_sh1.ply", splat_ply(1))
# points PLY: the layout export::ply writes (float xyz, uchar rgb).
head = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
put("points_ply", "two.ply", head + struct.pack("<fffBBBfffBBB", 1, 2, 3, 10, 20, 30, -1, 0.5, 4, 200, 100, 0))
# trajectories: TUM and KITTI.
put("trajectory", "gt.tum", first_lines(os.path.join(FIX, "eval", "gt.tum"), 12))
put("trajectory", "kitti.txt", first_lines(os.path.join(FIX, "kitti", "poses", "00.txt"), 6))
# calibration: the malformed fixture, TUM's freiburg1 line and a distorted one.
put("calibration", "malformed.txt", open(os.path.join(FIX, "tum", "malformed_calibration", "calibration.txt"), "rb").read())
put("calibration", "fr1.txt", "517.3 516.5 318.6 255.3\n")
put("calibration", "distorted.txt", "# fx fy cx cy d0 d1 d2 d3 d4\n517.3 516.5 318.6 255.3 0.2624 -0.9531 -0.0054 0.0026 1.1633\n")
# COLMAP: cameras \0 images \0 points.
cams = "# Camera list\n1 PINHOLE 160 120 131.25 131.25 80 60\n2 OPENCV 64 48 50 50 32 24 0.1 -0.01 0.001 0.002\n"
imgs = "# Image list\n1 1 0 0 0 0 0 0 1 a.png\n\n2 0.9238795 0 0.3826834 0 0.1 0 0 2 b.png\n10.5 20.5 1 30 40 -1\n"
pts = "# 3D points\n1 0.5 0.5 2.0 255 128 0 0.1 1 0 2 0\n"
put("colmap", "model", (cams + "\0" + imgs + "\0" + pts).encode())
# transforms.json: nerfstudio's layout.
put("transforms", "transforms.json", json.dumps({
    "camera_model": "OPENCV", "fl_x": 131.25, "fl_y": 131.25, "cx": 80.5, "cy": 60.5, "w": 160, "h": 120,
    "k1": 0, "k2": 0, "p1": 0, "p2": 0,
    "frames": [{"file_path": "images/a.png", "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}],
}, indent=1))
# Depth-Anything config.json: the fixtures'.
for f in sorted(os.listdir(os.path.join(FIX, "depth"))):
    if f.endswith(".config.json"):
        put("depth_config", f, open(os.path.join(FIX, "depth", f), "rb").read())
# KITTI calib.txt: the fixtures' two sequences and a short one.
for seq in ["00", "01"]:
    put("kitti_calibration", "seq" + seq, open(os.path.join(FIX, "kitti", "sequences", seq, "calib.txt"), "rb").read())
put("kitti_calibration", "short", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")

# colmap_binary: COLMAP's own binary models (tests/fixtures/colmap/, pycolmap), as
# u16 len(cameras.bin), u16 len(images.bin), the two files, then points3D.bin.
def colmap_binary(folder):
    parts = [open(os.path.join(folder, f), "rb").read() for f in ["cameras.bin", "images.bin", "points3D.bin"]]
    return struct.pack("<HH", len(parts[0]), len(parts[1])) + b"".join(parts)
put("colmap_binary", "models", colmap_binary(os.path.join(FIX, "colmap", "models", "bin")))
put("colmap_binary", "fisheye", colmap_binary(os.path.join(FIX, "colmap", "fisheye", "bin")))

# tum_file_list: the committed Freiburg-1 lists and a malformed one.
for rel in ["rgbd_dataset_freiburg1_xyz/rgb.txt", "rgbd_dataset_freiburg1_xyz/depth.txt", "malformed_rgb_list/rgb.txt"]:
    put("tum_file_list", rel.replace("/", "_"), open(os.path.join(FIX, "tum", rel), "rb").read())
# kitti_times: KITTI's layout (scientific notation, one per line).
put("kitti_times", "three", "0.000000e+00\n1.036203e-01\n2.072408e-01\n")
put("kitti_times", "two_fields", "0.0 1.0\n")
# sift_observations: a frame-count byte, then the SIFT stage's [M, 4] float32
# (track, frame, x, y): one track over two frames, a frame out of range, ids
# that no observations back.
put("sift_observations", "two", b"\x02" + npy([2, 4], [0, 0, 10.5, 20.5, 0, 1, 11.5, 19.5]))
put("sift_observations", "frame_out", b"\x01" + npy([1, 4], [0, 7, 1.0, 1.0]))
put("sift_observations", "huge_id", b"\x02" + npy([2, 4], [4e9, 0, 1.0, 1.0, 4e9, 1, 1.0, 1.0]))


# stage_cache: journals as a run, a killed run (a `writing` line, a torn last line) and
# another run's inputs leave them, for the inputs the harness opens with.
def fnv1a(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


canonical = json.dumps({"frames": 3}, separators=(",", ":"))
key = "key %016x %s\n" % (fnv1a(canonical.encode()), canonical)
done = "writing poses.json\ndone 4 %016x poses.json\n" % fnv1a(b"abcd")
put("stage_cache", "finished", key + done)
put("stage_cache", "killed", key + done + "writing points.ply\ndone 12 00")
put("stage_cache", "other_inputs", "key 0123456789abcdef {}\n" + done)
# checkpoint: a real one, from `splat` on a 4-frame 32x24 room (4 steps, 8 splats, SH 1):
#   splatting-tapir synth --scene textured-room --frames 4 --width 32 --height 24 --out room
#   splatting-tapir splat room --out sp --iterations 4 --checkpoint-every 2 --max-points 12 \
#       --sh-degree 1 --eval-every 0
# copied by hand to corpus/checkpoint/tiny (this script does not run the binary).
# depth_png: 16-bit depth maps of the Freiburg-1 fixture.
for name in sorted(os.listdir(os.path.join(FIX, "tum", "rgbd_dataset_freiburg1_xyz", "depth")))[:2]:
    put("depth_png", name, open(os.path.join(FIX, "tum", "rgbd_dataset_freiburg1_xyz", "depth", name), "rb").read())
# view_script: every step the viewer's script knows, and a bad line.
put("view_script", "all_steps", "# a walk\ncamera 1\nkey ArrowRight\nkey KeyW 0.5\ndrag 30 -10\nscroll 2\n"
    "double-click 10 12\nresize 64 48\nwait 3\nscreenshot a.png\nquit\n")
put("view_script", "bad_key", "key NoSuchKey\n")
