#!/usr/bin/env python3
"""Checks a splats.ply against INRIA 3DGS's layout with an independent reader (plyfile).

The layout SuperSplat, gsplat, brush and the INRIA viewers read, and that
`splatting_tapir::splat::ply::write_ply` writes: binary little-endian, one `vertex` element of
float32 properties, exactly

    x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0 .. f_rest_{3(K-1)-1}
    opacity scale_0 scale_1 scale_2 rot_0 rot_1 rot_2 rot_3

in that order, K = (degree + 1)^2 SH coefficients per channel (f_rest channel-major), opacity as
a logit, scales as logs, rotations w-first. Checked: that layout (names, order, float32, no other
element with rows), the splat count (--count), every value finite, every opacity after the
sigmoid strictly inside (0, 1) (computed in float64, so a logit beyond about +-36 saturates and
is reported), every quaternion non-zero. Prints a summary (count, SH degree, bounds, mean
opacity, mean scale after exp) and exits 1 with one line per problem found.

Pinned: plyfile 1.1.5, numpy 2.4.6 (tools/requirements-ply.txt).

    python3.11 -m venv /work/venv-ply
    /work/venv-ply/bin/pip install -r tools/requirements-ply.txt
    /work/venv-ply/bin/python tools/check_splat_ply.py out/splats.ply [--count N]
"""

import argparse
import sys

import numpy as np
from plyfile import PlyData, PlyListProperty

# Higher SH coefficients (3 per extra coefficient) -> SH degree.
DEGREE_OF_REST = {0: 0, 9: 1, 24: 2, 45: 3}


def inria_names(degree):
    """The vertex property names, in order, of an INRIA file at `degree`."""
    rest = 3 * ((degree + 1) ** 2 - 1)
    return (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        + [f"f_rest_{i}" for i in range(rest)]
        + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    )


def check_layout(ply, problems):
    """Checks encoding, elements and property names/types; returns (vertex, degree) or None."""
    if ply.text or ply.byte_order != "<":
        encoding = "ascii" if ply.text else "binary_big_endian"
        problems.append(f"format is {encoding}, binary_little_endian expected")
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        problems.append(f"no element 'vertex' (elements: {names})")
        return None
    for e in ply.elements:
        if e.name != "vertex" and e.count > 0:
            problems.append(f"element '{e.name}' with {e.count} rows besides 'vertex'")
    vertex = ply["vertex"]
    props = vertex.properties
    got = [p.name for p in props]
    rest = sum(1 for n in got if n.startswith("f_rest_"))
    if rest not in DEGREE_OF_REST:
        problems.append(f"{rest} f_rest_* properties: 0, 9, 24 or 45 expected")
        return None
    degree = DEGREE_OF_REST[rest]
    want = inria_names(degree)
    if got != want:
        first = next(
            (i for i, (g, w) in enumerate(zip(got, want)) if g != w), min(len(got), len(want))
        )
        problems.append(
            f"vertex properties differ from INRIA's degree-{degree} layout at position {first}: "
            f"got {got[first:first + 3]}, expected {want[first:first + 3]} "
            f"({len(got)} properties, {len(want)} expected)"
        )
    for p in props:
        if isinstance(p, PlyListProperty):
            problems.append(f"property '{p.name}' is a list, float expected")
        elif p.val_dtype != "f4":
            problems.append(f"property '{p.name}' has dtype {p.val_dtype}, float32 (f4) expected")
    return vertex, degree


def column(vertex, name):
    """One property's values as float64."""
    return np.asarray(vertex[name], dtype=np.float64)


def check_values(vertex, problems):
    """Checks finiteness, opacities and quaternions; returns the arrays the summary uses."""
    for p in vertex.properties:
        values = column(vertex, p.name)
        bad = np.count_nonzero(~np.isfinite(values))
        if bad:
            problems.append(f"{bad} non-finite values of '{p.name}'")
    logits = column(vertex, "opacity")
    with np.errstate(over="ignore"):
        opacity = 1.0 / (1.0 + np.exp(-logits))
    outside = np.count_nonzero(~((opacity > 0.0) & (opacity < 1.0)))
    if outside:
        problems.append(
            f"{outside} opacities after the sigmoid not strictly inside (0, 1) in float64 "
            f"(NaN, or a logit beyond about +-36.7: logits {np.nanmin(logits):.6g} to "
            f"{np.nanmax(logits):.6g})"
        )
    quats = np.stack([column(vertex, f"rot_{i}") for i in range(4)], axis=1)
    norms = np.linalg.norm(quats, axis=1)
    zero = np.count_nonzero(~(norms > 0.0))
    if zero:
        problems.append(f"{zero} zero (or NaN) quaternions")
    means = np.stack([column(vertex, a) for a in "xyz"], axis=1)
    scales = np.exp(np.stack([column(vertex, f"scale_{i}") for i in range(3)], axis=1))
    return means, opacity, scales


def summarise(path, degree, means, opacity, scales):
    print(f"{path}: {len(means)} splats, SH degree {degree}")
    if len(means) == 0:
        return
    lo, hi = np.nanmin(means, axis=0), np.nanmax(means, axis=0)
    print(f"  bounds min {np.array2string(lo, precision=4)} max {np.array2string(hi, precision=4)}")
    print(f"  mean opacity {np.nanmean(opacity):.4f}")
    print(
        f"  mean scale (exp) {np.nanmean(scales):.6g}, per axis "
        f"{np.array2string(np.nanmean(scales, axis=0), precision=6)}"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("path", help="splats.ply to check")
    parser.add_argument("--count", type=int, help="the number of splats expected")
    args = parser.parse_args()
    try:
        ply = PlyData.read(args.path)
    except Exception as e:  # plyfile raises several types for bad files
        print(f"check_splat_ply: {args.path}: cannot read: {e}", file=sys.stderr)
        return 1
    problems = []
    layout = check_layout(ply, problems)
    if layout is not None:
        vertex, degree = layout
        if args.count is not None and vertex.count != args.count:
            problems.append(f"{vertex.count} splats, {args.count} expected")
        needed = {"x", "y", "z", "opacity"} | {f"scale_{i}" for i in range(3)} | {
            f"rot_{i}" for i in range(4)
        }
        missing = sorted(needed - {p.name for p in vertex.properties})
        if missing:
            problems.append(f"missing properties {missing}")
        else:
            summarise(args.path, degree, *check_values(vertex, problems))
    for p in problems:
        print(f"check_splat_ply: {args.path}: {p}", file=sys.stderr)
    if problems:
        print(f"check_splat_ply: {args.path}: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    print("  OK: INRIA 3DGS layout")
    return 0


if __name__ == "__main__":
    sys.exit(main())
