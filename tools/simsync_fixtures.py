#!/usr/bin/env python3
"""Writes the SIM-Sync cross-check fixtures in tests/fixtures/simsync/.

An independent implementation in numpy + cvxpy: synthetic lifted correspondences, the view-graph
rule, the cost matrix C (translations eliminated), the Shor SDP solved by cvxpy (Clarabel, with
SCS as a second opinion printed to stdout), rounding to poses and translations. The Rust test
rebuilds the problem from the observations and compares objective and poses.

Pinned versions (tools/requirements-simsync.txt): cvxpy 1.9.3, clarabel 0.11.1, scs 3.3.2,
numpy 2.4.6, scipy 1.17.1.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install -r tools/requirements-simsync.txt
    /tmp/venv/bin/python tools/simsync_fixtures.py

Fixture format (one record per line, `#` starts a comment):
    frames N | min_shared_tracks K | temporal_window W|none | max_neighbours M|none
    scale_regularisation LAMBDA
    obs FRAME TRACK X Y Z WEIGHT
    objective F            (cvxpy optimal SDP value)
    pose FRAME S R00 R01 R02 R10 R11 R12 R20 R21 R22 T0 T1 T2   (x_world = S R p + T)
"""
import os

import cvxpy as cp
import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "simsync")


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def synth(n, m, noise, seed, visible, weighted):
    """Returns obs[frame] = list of (track, point, weight)."""
    rng = np.random.default_rng(seed)
    poses = [(1.0, np.eye(3), np.zeros(3))]
    for _ in range(1, n):
        poses.append((rng.uniform(0.6, 1.6), random_rotation(rng), rng.uniform(-2, 2, 3)))
    pts = rng.uniform(-3, 3, (m, 3))
    obs = []
    for i, (s, r, t) in enumerate(poses):
        frame = []
        for k in range(m):
            if visible(i, k):
                p = r.T @ (pts[k] - t) / s + noise * rng.normal(size=3)
                w = rng.uniform(0.5, 1.5) if weighted else 1.0
                frame.append((k, p, w))
        obs.append(frame)
    return obs


def view_graph(obs, k, window, max_nb):
    """Edges (i, j) -> list of (p, q, w) by the rule documented in src/pose/simsync/graph.rs."""
    n = len(obs)
    idx = [{t: (p, w) for t, p, w in f} for f in obs]
    shared = {}
    for i in range(n):
        for j in range(i + 1, n):
            if window is not None and j - i > window:
                continue
            c = len(set(idx[i]) & set(idx[j]))
            if c >= k:
                shared[(i, j)] = c
    if max_nb is None:
        keep = set(shared)
    else:
        keep = set()
        for f in range(n):
            cand = [(g, shared[(min(f, g), max(f, g))]) for g in range(n) if g != f and (min(f, g), max(f, g)) in shared]
            cand.sort(key=lambda e: (-e[1], abs(f - e[0]), e[0]))
            for g, _ in cand[:max_nb]:
                keep.add((min(f, g), max(f, g)))
    edges = {}
    for i, j in sorted(keep):
        common = sorted(set(idx[i]) & set(idx[j]))
        edges[(i, j)] = [(idx[i][t][0], idx[j][t][0], idx[i][t][1] * idx[j][t][1]) for t in common]
    return edges


def cost(n, edges):
    q1 = np.zeros((n, n))
    q2 = np.zeros((3 * n, 3 * n))
    v = np.zeros((3 * n, n))
    for (i, j), corr in edges.items():
        for p, q, w in corr:
            a, b = slice(3 * i, 3 * i + 3), slice(3 * j, 3 * j + 3)
            q1[i, i] += w
            q1[j, j] += w
            q1[i, j] -= w
            q1[j, i] -= w
            q2[a, a] += w * np.outer(p, p)
            q2[b, b] += w * np.outer(q, q)
            q2[a, b] -= w * np.outer(p, q)
            q2[b, a] -= w * np.outer(q, p)
            v[a, i] += w * p
            v[a, j] -= w * p
            v[b, i] -= w * q
            v[b, j] += w * q
    vbar, q1bar = v[:, 1:], q1[1:, 1:]
    c = q2 - vbar @ np.linalg.solve(q1bar, vbar.T)
    amap = -np.linalg.solve(q1bar, vbar.T)
    return 0.5 * (c + c.T), amap


def solve_sdp(c, n, lam, solver, **kw):
    z = cp.Variable((3 * n, 3 * n), PSD=True)
    cons = [z[0:3, 0:3] == np.eye(3)]
    for i in range(1, n):
        b = 3 * i
        cons += [z[b, b] == z[b + 1, b + 1], z[b, b] == z[b + 2, b + 2]]
        cons += [z[b, b + 1] == 0, z[b, b + 2] == 0, z[b + 1, b + 2] == 0]
    obj = cp.trace(c @ z)
    if lam > 0:
        obj = obj + lam * cp.sum_squares(cp.hstack([z[3 * i, 3 * i] - 1 for i in range(1, n)]))
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=solver, **kw)
    return prob.value, z.value


def project(m):
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1, 1, d]) @ vt
    return np.trace(r.T @ m) / 3, r


def round_z(z, n, amap):
    w, u = np.linalg.eigh(z)
    x = np.diag(np.sqrt(np.maximum(w[-3:][::-1], 0))) @ u[:, -3:][:, ::-1].T
    x = np.linalg.inv(x[:, 0:3]) @ x
    poses = [project(x[:, 3 * i : 3 * i + 3]) for i in range(n)]
    xs = np.hstack([s * r for s, r in poses])
    t = np.hstack([np.zeros((3, 1)), xs @ amap.T])
    return [(s, r, t[:, i]) for i, (s, r) in enumerate(poses)]


def write(name, n, obs, k, window, max_nb, lam):
    edges = view_graph(obs, k, window, max_nb)
    c, amap = cost(n, edges)
    f, z = solve_sdp(c, n, lam, cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    f_scs, _ = solve_sdp(c, n, lam, cp.SCS, eps=1e-9, max_iters=200000)
    print(f"{name}: {len(edges)} edges, cvxpy+Clarabel {f:.12g}, cvxpy+SCS {f_scs:.12g}")
    poses = round_z(z, n, amap)
    fmt = lambda a: " ".join(repr(float(v)) for v in a)
    lines = [
        "# SIM-Sync cross-check fixture written by tools/simsync_fixtures.py",
        f"# cvxpy {cp.__version__}, numpy {np.__version__}; SDP solved by cvxpy + Clarabel (SCS: {float(f_scs)!r})",
        f"frames {n}",
        f"min_shared_tracks {k}",
        f"temporal_window {window if window is not None else 'none'}",
        f"max_neighbours {max_nb if max_nb is not None else 'none'}",
        f"scale_regularisation {lam!r}",
    ]
    for i, frame in enumerate(obs):
        for t, p, w in frame:
            lines.append(f"obs {i} {t} {fmt(p)} {w!r}")
    lines.append(f"objective {float(f)!r}")
    for i, (s, r, t) in enumerate(poses):
        lines.append(f"pose {i} {float(s)!r} {fmt(r.reshape(-1))} {fmt(t)}")
    with open(os.path.join(OUT, name), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def main():
    os.makedirs(OUT, exist_ok=True)
    obs = synth(6, 30, 0.02, 11, lambda i, k: True, False)
    write("complete_n6.txt", 6, obs, 3, None, None, 0.0)
    obs = synth(10, 100, 0.03, 12, lambda i, k: abs(i - k % 10) <= 2, True)
    write("window_weighted_n10.txt", 10, obs, 4, 3, 3, 0.5)


if __name__ == "__main__":
    main()
