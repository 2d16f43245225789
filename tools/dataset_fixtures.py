"""Writes the small TUM RGB-D and KITTI fixtures under tests/fixtures/{tum,kitti}
(standard library only: PNGs are encoded by hand). Run from the repository root."""

import os
import struct
import zlib


def png(path, width, height, channels, bits, pixel):
    """pixel(x, y) -> tuple of `channels` ints."""
    color_type = {1: 0, 3: 2}[channels]
    rows = b""
    fmt = ">" + ("H" if bits == 16 else "B") * channels
    for y in range(height):
        rows += b"\x00" + b"".join(struct.pack(fmt, *pixel(x, y)) for x in range(width))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    head = struct.pack(">IIBBBBB", width, height, bits, color_type, 0, 0, 0)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(rows, 9)) + chunk(b"IEND", b""))


def write(path, text):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)


TUM = "tests/fixtures/tum/rgbd_dataset_freiburg1_xyz"
rgb_t = ["1305031102.175304", "1305031102.211214", "1305031102.243211", "1305031102.275326"]
depth_t = ["1305031102.160407", "1305031102.226738", "1305031102.262886"]
for i, t in enumerate(rgb_t):
    png(f"{TUM}/rgb/{t}.png", 640, 480, 3, 8, lambda x, y, i=i: (40 * i, 100, 200))
for i, t in enumerate(depth_t):
    # 1 m + 0.1 m per frame on the left half, no measurement (0) on the right.
    png(f"{TUM}/depth/{t}.png", 640, 480, 1, 16, lambda x, y, i=i: ((5000 + 500 * i) if x < 320 else 0,))
write(f"{TUM}/rgb.txt", "# color images\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp filename\n"
      + "".join(f"{t} rgb/{t}.png\n" for t in rgb_t))
write(f"{TUM}/depth.txt", "# depth maps\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp filename\n"
      + "".join(f"{t} depth/{t}.png\n" for t in depth_t))
gt = "# ground truth trajectory\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp tx ty tz qx qy qz qw\n"
for k in range(12):
    t = 1305031102.1700 + 0.01 * k
    gt += f"{t:.4f} {1.3 + 0.01 * k:.4f} 0.6 1.6 0.6 0.65 -0.3 -0.3\n"
write(f"{TUM}/groundtruth.txt", gt)

BAD = "tests/fixtures/tum"
first = f"../rgbd_dataset_freiburg1_xyz/rgb/{rgb_t[0]}.png"
write(f"{BAD}/malformed_rgb_list/rgb.txt", "# color images\n# timestamp filename\n"
      f"{rgb_t[0]} {first}\n1305031102.211214\n")
write(f"{BAD}/malformed_groundtruth/rgb.txt", f"{rgb_t[0]} {first}\n")
write(f"{BAD}/malformed_groundtruth/groundtruth.txt",
      "# timestamp tx ty tz qx qy qz qw\n1305031102.1700 0 0 0 0 0 0 1\n1305031102.1800 0 0 zero 0 0 0 1\n")
write(f"{BAD}/malformed_calibration/rgb.txt", f"{rgb_t[0]} {first}\n")
write(f"{BAD}/malformed_calibration/calibration.txt", "# fx fy cx cy k1 k2 p1 p2 k3\n517.3 516.5 318.6 255.3 0.26\n")

KITTI = "tests/fixtures/kitti"
calib = (
    "P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n"
    "P1: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.861448000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n"
    "P2: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 4.538225000000e+01 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 -1.130887000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.779761000000e-03\n"
    "P3: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.372877000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 2.369057000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.915215000000e-03\n"
    "Tr: 4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 -7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01\n"
)
write(f"{KITTI}/sequences/00/calib.txt", calib)
write(f"{KITTI}/sequences/00/times.txt", "0.000000e+00\n1.036224e-01\n2.072449e-01\n")
for i in range(3):
    png(f"{KITTI}/sequences/00/image_0/{i:06d}.png", 12, 4, 1, 8, lambda x, y, i=i: (50 * i,))
    png(f"{KITTI}/sequences/00/image_2/{i:06d}.png", 12, 4, 3, 8, lambda x, y, i=i: (50 * i, 0, 0))
write(f"{KITTI}/poses/00.txt",
      "1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00\n"
      "9.999978e-01 5.272628e-04 -2.066935e-03 -4.690294e-02 -5.296506e-04 9.999992e-01 -1.154865e-03 -2.839928e-02 2.066324e-03 1.155958e-03 9.999971e-01 8.586941e-01\n"
      "9.999910e-01 1.048972e-03 -4.131348e-03 -9.374345e-02 -1.058514e-03 9.999968e-01 -2.308104e-03 -5.676064e-02 4.128913e-03 2.312456e-03 9.999887e-01 1.716275e+00\n")
write(f"{KITTI}/sequences/01/calib.txt", calib.replace(" 3.779761000000e-03\n", "\n"))
png(f"{KITTI}/sequences/01/image_0/000000.png", 12, 4, 1, 8, lambda x, y: (0,))
