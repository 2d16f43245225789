"""Writes the TAP-Vid metric fixture the Rust tests compare `eval::tracks`
against: random ground truth and predictions scored by tapnet's own
`compute_tapvid_metrics` (tapnet/tapvid/evaluation_datasets.py at commit
c2cbab81), in both of its query modes.

Only that function is taken from the checkout (its module imports
TensorFlow at the top, which the metric does not use): it is read out of the
file with `ast` and run unchanged. numpy 2.4.6. Run from the repository root:

    git clone https://github.com/google-deepmind/tapnet /tmp/tapnet-src
    git -C /tmp/tapnet-src checkout c2cbab81
    python3 tools/tapvid_metric_fixtures.py --tapnet /tmp/tapnet-src

Writes tests/fixtures/tapvid/{case.json}: the arrays and the metrics.
Positions straddle the thresholds (distances of exactly 1, 2, 4, 8, 16 px
are included: TAP-Vid counts a point within a threshold only when strictly
closer).
"""
import argparse
import ast
import json
import pathlib

import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "tapvid"


def load_metric(tapnet: pathlib.Path):
    path = tapnet / "tapnet" / "tapvid" / "evaluation_datasets.py"
    tree = ast.parse(path.read_text())
    fn = next(
        n for n in tree.body
        if isinstance(n, ast.FunctionDef) and n.name == "compute_tapvid_metrics"
    )
    module = ast.Module(body=[fn], type_ignores=[])
    scope = {"np": np, "Mapping": dict}
    exec(compile(module, str(path), "exec"), scope)
    return scope["compute_tapvid_metrics"]


def case(rng: np.random.Generator, n: int, t: int):
    queries = np.zeros((n, 3))
    queries[:, 0] = rng.integers(0, t, n)
    gt = rng.uniform(0, 256, (n, t, 2))
    queries[:, 1] = gt[np.arange(n), queries[:, 0].astype(int), 1]
    queries[:, 2] = gt[np.arange(n), queries[:, 0].astype(int), 0]
    gt_occ = rng.random((n, t)) < 0.25
    # Errors from 0 to 30 px, some exactly on a threshold.
    radius = rng.choice([0.3, 0.99, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 30.0], (n, t))
    angle = rng.uniform(0, 2 * np.pi, (n, t))
    axis = rng.random((n, t)) < 0.3
    # Along an axis the distance is exact in floating point.
    angle = np.where(axis, 0.0, angle)
    pred = gt + np.stack([radius * np.cos(angle), radius * np.sin(angle)], -1)
    pred_occ = np.where(rng.random((n, t)) < 0.8, gt_occ, ~gt_occ)
    return queries, gt_occ, gt, pred_occ, pred


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tapnet", type=pathlib.Path, required=True)
    args = ap.parse_args()
    metric = load_metric(args.tapnet)
    rng = np.random.default_rng(20261215)
    queries, gt_occ, gt, pred_occ, pred = case(rng, 48, 14)
    out = {
        "tapnet_commit": "c2cbab81",
        "queries_tyx": queries.tolist(),
        "gt_occluded": gt_occ.astype(int).tolist(),
        "gt_tracks_xy": gt.tolist(),
        "pred_occluded": pred_occ.astype(int).tolist(),
        "pred_tracks_xy": pred.tolist(),
    }
    for mode in ["strided", "first"]:
        m = metric(queries[None], gt_occ[None], gt[None], pred_occ[None], pred[None], mode)
        out[mode] = {k: float(v[0]) for k, v in m.items()}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "case.json").write_text(json.dumps(out))
    print(json.dumps({k: out[k] for k in ["strided", "first"]}, indent=1))


if __name__ == "__main__":
    main()
