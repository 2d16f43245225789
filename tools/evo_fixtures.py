"""Writes the trajectory-metric fixtures the Rust tests compare against:
two TUM trajectories and evo's APE/RPE statistics on them.

Pinned: evo==1.31.0 (with the numpy and scipy it pulls). Run from the repository root:
    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install evo==1.31.0
    /tmp/venv/bin/python tools/evo_fixtures.py
"""
import copy
import pathlib

import numpy as np
from evo.core import lie_algebra as lie
from evo.core import metrics
from evo.core.units import Unit
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "eval"


def write_tum(path, stamps, poses):
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, T in zip(stamps, poses):
            q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x y z w
            vals = [t, *T[:3, 3], *q]
            f.write(" ".join(repr(float(v)) for v in vals) + "\n")


def main():
    rng = np.random.default_rng(7)
    n = 60
    stamps = 1000.0 + 0.1 * np.arange(n)
    gt = []
    for i in range(n):
        a = 2 * np.pi * i / n
        R = Rotation.from_euler("zyx", [a + 0.3 * np.sin(3 * a), 0.2 * np.cos(a), 0.1 * np.sin(2 * a)]).as_matrix()
        gt.append(lie.se3(R, np.array([2 * np.cos(a), 1.5 * np.sin(a), 0.3 * np.sin(2 * a)])))
    # Estimate: gt in another frame and scale, plus pose noise.
    S_R = Rotation.from_euler("xyz", [0.4, -0.7, 1.1]).as_matrix()
    s, S_t = 0.7, np.array([0.5, -1.0, 2.0])
    est = []
    for T in gt:
        noise_R = Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix()
        R = S_R @ T[:3, :3] @ noise_R
        t = s * (S_R @ T[:3, 3]) + S_t + rng.normal(scale=0.02, size=3)
        est.append(lie.se3(R, t))
    OUT.mkdir(parents=True, exist_ok=True)
    write_tum(OUT / "gt.tum", stamps, gt)
    write_tum(OUT / "est.tum", stamps, est)

    ref = file_interface.read_tum_trajectory_file(str(OUT / "gt.tum"))
    raw = file_interface.read_tum_trajectory_file(str(OUT / "est.tum"))
    lines = ["# evo 1.31.0 statistics: <metric>_<alignment>_<part> <rmse mean median std min max sse>"]
    stats = lambda m: " ".join(repr(float(m.get_statistic(k))) for k in (
        metrics.StatisticsType.rmse, metrics.StatisticsType.mean, metrics.StatisticsType.median,
        metrics.StatisticsType.std, metrics.StatisticsType.min, metrics.StatisticsType.max,
        metrics.StatisticsType.sse))
    for name, align, scale in [("none", False, False), ("se3", True, False), ("sim3", True, True)]:
        e = copy.deepcopy(raw)
        if align:
            e.align(ref, correct_scale=scale)
        for part, rel in [("trans", metrics.PoseRelation.translation_part),
                          ("rot", metrics.PoseRelation.rotation_angle_deg)]:
            ape = metrics.APE(rel)
            ape.process_data((ref, e))
            lines.append(f"ape_{name}_{part} {stats(ape)}")
            for delta in (1, 4):
                rpe = metrics.RPE(rel, delta=delta, delta_unit=Unit.frames, all_pairs=False)
                rpe.process_data((ref, e))
                lines.append(f"rpe{delta}_{name}_{part} {stats(rpe)}")
    (OUT / "evo_stats.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
