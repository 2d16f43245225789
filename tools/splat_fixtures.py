#!/usr/bin/env python3
"""Writes the 3D Gaussian Splatting parity fixtures in tests/fixtures/splat/.

The reference is gsplat's pure-PyTorch implementation, gsplat/cuda/_torch_impl.py of the PyPI
release gsplat==1.5.3 (nerfstudio-project/gsplat). That file is loaded by its path (see
load_torch_impl): importing `gsplat` or `gsplat.cuda._wrapper` is avoided, so the CUDA extension
is never JIT-built and everything runs on the CPU. gsplat 1.5.3 has no gsplat/cuda/_math.py.
Inputs come from numpy's seeded PCG64 generator (SEED plus a per-case offset) and are stored
as float32; the projection and SH references are evaluated in float64 on those float32 values
and stored rounded to float32 (the float32 evaluation is checked to give the same radii), the
tile lists and the raster case in float32. Gradients are torch autograd vector-Jacobian
products of the reference for the seeded cotangents stored beside them. Files are written with
a sorted header (save_sorted), so a rerun reproduces them byte for byte.

Pinned: gsplat 1.5.3, torch 2.5.1, numpy 2.4.6, safetensors 0.8.0 (tools/requirements-splat.txt).

    python3.11 -m venv /work/venv-splat
    /work/venv-splat/bin/pip install -r tools/requirements-splat.txt
    /work/venv-splat/bin/python tools/splat_fixtures.py

Conventions (all of gsplat's):
  * Arrays are row-major (C order). float32 unless noted; integer arrays are int32, except
    isect_ids, int64 (safetensors I64), also split into int32 isect_ids_hi / isect_ids_lo.
  * gsplat's camera axis C (and image axis I) of size 1 is squeezed: radii [N,2], not [1,N,2].
  * quats [N,4] are (w, x, y, z), unnormalised; gsplat normalises them (F.normalize, eps 1e-12)
    before R = the usual rotation matrix of a unit quaternion; covars = R S S^T R^T with
    S = diag(scales). scales are the linear scales actually used, float32(exp(log_scales));
    opacities are already sigmoided.
  * viewmat [4,4] is world-to-camera, p_cam = viewmat[:3,:3] @ p_world + viewmat[:3,3]
    (OpenCV camera: +z forward, +x right, +y down). K [3,3] = [[fx,0,cx],[0,fy,cy],[0,0,1]].
  * Pixel coordinates: means2d = (fx x/z + cx, fy y/z + cy), the image spans [0,W] x [0,H];
    pixel (column j, row i) has its centre at (j + 0.5, i + 0.5) (gsplat's rasterizer and
    `accumulate` both add 0.5). Images are [H, W, C]; pixel_id = i * W + j.
  * conics [N,3] = (a, b, c) of the inverse of the blurred 2D covariance [[a,b],[b,c]];
    the rasterizer's sigma = 0.5 (a dx^2 + c dy^2) + b dx dy, alpha = min(0.999, o exp(-sigma)).
  * Scalar settings are strings in the safetensors metadata (width, height, eps2d, near_plane,
    far_plane, tile_size, ...), plus gsplat_version, torch_version, seed.

projection_pinhole.safetensors / projection_antialiased.safetensors (N = 64, W = 64, H = 48):
  inputs   means [N,3] world; quats [N,4]; scales [N,3]; log_scales [N,3]; opacities [N];
           viewmat [4,4]; K [3,3]; group [N] int32 (how the Gaussian was placed: 0 in the
           frustum, 1 behind the camera, 2 around the near plane, 3 outside the frustum,
           4 large scales, 5 far away and tiny)
  interm.  covars [N,3,3] world covariance from _quat_scale_to_covar_preci; means_cam [N,3]
           and covars_cam [N,3,3] from _world_to_cam; covars2d [N,2,2] the 2D covariance
           from _persp_proj BEFORE the eps2d blur
  outputs  of _fully_fused_projection(means, covars, viewmat[None], K[None], W, H, eps2d=0.3,
           near_plane=0.01, far_plane=1e10, calc_compensations=<case>, camera_model="pinhole"):
           radii [N,2] int32 (x, y); means2d [N,2]; depths [N] (camera z); conics [N,3];
           compensations [N] (antialiased case only)
           radii_cuda [N,2] int32: NOT from the torch reference, a transcription of the CUDA
           kernel's culling (ProjectionEWA3DGSFused.cu) with opacities passed, as
           gsplat.rasterization() does; see radii_cuda_port
  cotang.  v_means2d [N,2], v_depths [N], v_conics [N,3], (v_compensations [N]): seeded
           normal, zero where radii == 0
  grads    grad_means [N,3], grad_quats [N,4] (w.r.t. the unnormalised quats), grad_scales
           [N,3], grad_log_scales [N,3] (= grad_scales * scales): exactly 0 where radii == 0
  The torch reference computes means2d/depths/conics/compensations for EVERY Gaussian (also the
  culled ones; the CUDA kernel leaves them 0): compare them only where radii > 0.

isect_pinhole.safetensors (the pinhole projection; tile_size 16, tile_width 4, tile_height 3):
  inputs   means2d [N,2], radii [N,2] int32, depths [N] (= projection_pinhole's)
  outputs  tiles_per_gauss [N] int32; isect_ids [n_isects] int64 sorted ascending,
           = tile_id << 32 | float_bits(depth) (image_id 0; tile_id = ty * tile_width + tx);
           isect_ids_hi / isect_ids_lo [n_isects] int32 (its high / low 32 bits);
           flatten_ids [n_isects] int32 (Gaussian index, in isect_ids order);
           isect_offsets [tile_height, tile_width] int32 (first index of each tile in
           isect_ids; a tile's range ends at the next tile's offset, the last at n_isects)

sh_0 .. sh_3.safetensors (N = 32, degree d, K = (d+1)^2):
  dirs [N,3] unnormalised view directions; coeffs [N,K,3]; colors [N,3] =
  _spherical_harmonics(d, dirs, coeffs) = sum_k Y_k(normalize(dirs)) coeffs[:,k,:], with NO +0.5
  and NO clamp; colors_rendered [N,3] = clamp_min(colors + 0.5, 0), the step that
  gsplat.rendering.rasterization() (and INRIA's computeColorFromSH) applies after it;
  v_colors [N,3] cotangent of colors; grad_coeffs [N,K,3], grad_dirs [N,3] (zero for d = 0).
  Basis order and signs are INRIA's: Y_0 = 0.28209479, Y_1..3 = -0.48860251 y, +0.48860251 z,
  -0.48860251 x, then the SH_C2 / SH_C3 terms (_eval_sh_bases_fast).

raster_small.safetensors (W = 32, H = 24, N = 16, RGB, tile_size 16, tile grid 2 x 2):
  gsplat's _rasterize_to_pixels is NOT CPU-capable (it calls the CUDA
  rasterize_to_indices_in_range and nerfacc), so this case's render is rasterize_port below, a
  transcription of RasterizeToPixels3DGSFwd.cu to torch, differentiated by autograd, and
  checked against a plain per-pixel float64 loop (check_raster_naive). Its projection and
  tile lists ARE gsplat's torch reference. 12 pixels end by T <= 1e-4 (the opaque stack) and
  one pixel has alpha clamped at 0.999 (metadata n_pixels_stopped, n_pairs_clamped).
  inputs   means2d [N,2], conics [N,3], colors [N,3], opacities [N], backgrounds [3], and the
           tile lists it used: radii [N,2] int32, depths [N], flatten_ids [n] int32,
           isect_offsets [2,2] int32; plus means/quats/scales/viewmat/K they were projected from
  outputs  render_colors [H,W,3] (background included: c + T_final * bg), render_alphas [H,W,1]
           (1 - T_final)
  cotang.  v_render_colors [H,W,3], v_render_alphas [H,W,1]
  grads    grad_means2d [N,2], grad_conics [N,3], grad_colors [N,3], grad_opacities [N],
           grad_backgrounds [3]

What the torch reference does (read from gsplat 1.5.3's _torch_impl.py):
  * _persp_proj: means2d uses the true x/z, y/z; the Jacobian J = [[fx/z, 0, -fx tx/z^2],
    [0, fy/z, -fy ty/z^2]] uses tx = z clamp(x/z, -(cx/fx + 0.3 tan_fovx),
    (W - cx)/fx + 0.3 tan_fovx), tan_fovx = 0.5 W / fx (ty likewise with H, cy, fy);
    covars2d = J R Sigma R^T J^T. Autograd of the clamp matches the CUDA persp_proj_vjp.
  * blur: cov = covars2d + eps2d I; det = max(det(cov), 1e-10); conics = (cov11, -(cov01 +
    cov10) / 2, cov00) / det; compensations = sqrt(max(0, det(covars2d) / det)).
  * radii = int(ceil(3.33 sqrt(cov00))), int(ceil(3.33 sqrt(cov11))) of the BLURRED cov, set to
    (0, 0) unless near_plane < z < far_plane (strict; behind-camera ones are z < near), then
    unless mean.x + rx > 0 and mean.x - rx < W and mean.y + ry > 0 and mean.y - ry < H. No
    opacity, no radius_clip, and the det > 0 test is vacuous after the clamp.
  * _isect_tiles: tile_min = clamp(floor(m / 16 - r / 16), 0, tiles), tile_max = clamp(ceil(m /
    16 + r / 16), 0, tiles) per axis, max exclusive; tiles_per_gauss = the product (0 if culled).

Every case asserts a margin to gsplat's discrete decisions (radius ceil, frustum test, tile
floor/ceil, FOV clamp of the Jacobian, alpha >= 1/255, alpha <= 0.999, T <= 1e-4) so an f32
reimplementation cannot land on the other side of one by rounding.
"""
import argparse
import importlib.metadata
import importlib.util
import math
import os
import sys

import numpy as np
import torch
from safetensors import safe_open
from safetensors.numpy import load_file
from sorted_safetensors import save_sorted

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "tests", "fixtures", "splat")
GSPLAT_VERSION = "1.5.3"
SEED = 20250731

EPS2D = 0.3
NEAR = 0.01
FAR = 1e10
TILE = 16
ALPHA_THRESHOLD = np.float32(1.0 / 255.0)  # gsplat Common.h


def load_torch_impl():
    """gsplat/cuda/_torch_impl.py as a stand-alone module.

    `import gsplat` runs gsplat/__init__.py, which imports cuda/_wrapper.py and the rest of the
    package; the file itself only needs torch and typing_extensions. find_spec on a top-level
    name does not execute the package.
    """
    version = importlib.metadata.version("gsplat")
    assert version == GSPLAT_VERSION, f"gsplat {version} installed, fixtures pin {GSPLAT_VERSION}"
    pkg = importlib.util.find_spec("gsplat")
    path = os.path.join(pkg.submodule_search_locations[0], "cuda", "_torch_impl.py")
    spec = importlib.util.spec_from_file_location("gsplat_torch_impl", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert "gsplat" not in sys.modules and "gsplat.cuda._backend" not in sys.modules
    return mod


def rotation(axis, angle):
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def camera(axis, angle, t, fx, fy, cx, cy):
    r = rotation(axis, angle)
    viewmat = np.eye(4)
    viewmat[:3, :3] = r
    viewmat[:3, 3] = t
    k = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    return viewmat.astype(np.float32), k.astype(np.float32)


def to_world(p_cam, viewmat):
    """World points whose camera coordinates are p_cam: R^T (p - t), row form (p - t) R."""
    r = viewmat[:3, :3].astype(np.float64)
    return ((p_cam - viewmat[:3, 3].astype(np.float64)) @ r).astype(np.float32)


def as_numpy(x):
    """A tensor as numpy, floating point as float32."""
    x = x.detach().numpy()
    return x.astype(np.float32) if x.dtype.kind == "f" else x


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def gaussians_in_camera(rng, n, z, u, v, log_s):
    """n Gaussians at camera z, x = u z, y = v z; each of z, u, v, log_s a (lo, hi) range."""
    zz = rng.uniform(*z, n)
    uu = rng.uniform(*u, n)
    vv = rng.uniform(*v, n)
    return np.stack([uu * zz, vv * zz, zz], 1), rng.uniform(*log_s, (n, 3))


# ---------------------------------------------------------------------------------------------
# projection

PIN_W, PIN_H = 64, 48
PIN_CAM = dict(axis=(0.3, -0.6, 0.74), angle=0.7, t=(0.4, -0.25, 1.3),
               fx=58.0, fy=52.5, cx=30.7, cy=25.3)


def pinhole_scene(seed):
    rng = np.random.default_rng(seed)
    ls_small = (math.log(0.02), math.log(0.3))
    parts = []  # (p_cam, log_scales, group)
    # 0: in the frustum (x/z in [-0.529, 0.574], y/z in [-0.482, 0.432] are on the image)
    parts.append(gaussians_in_camera(rng, 38, (1.5, 8.0), (-0.5, 0.55), (-0.45, 0.4), ls_small)
                 + (0,))
    # 1: behind the camera
    parts.append(gaussians_in_camera(rng, 6, (-4.0, -0.3), (-0.4, 0.4), (-0.4, 0.4), ls_small)
                 + (1,))
    # 2: around the near plane (0.01): two culled, three kept with huge 2D footprints
    zn = np.array([0.004, 0.009, 0.0115, 0.016, 0.03])
    un, vn = rng.uniform(-0.3, 0.3, 5), rng.uniform(-0.3, 0.3, 5)
    parts.append((np.stack([un * zn, vn * zn, zn], 1),
                  rng.uniform(math.log(0.002), math.log(0.02), (5, 3)), 2))
    # 3: outside the frustum (beyond the Jacobian's FOV clamp, 1.3x the half FOV), some large
    #    enough to reach into the image
    p3, l3 = gaussians_in_camera(rng, 8, (2.0, 6.0), (0.8, 1.5), (-0.4, 0.4), ls_small)
    sign = np.array([1, -1, 1, -1, 1, -1, 1, -1], np.float64)
    p3[:, 0] *= sign
    p3[6:, [0, 1]] = p3[6:, [1, 0]]  # the last two off the top / bottom instead
    l3[:4] = rng.uniform(math.log(0.6), math.log(1.5), (4, 3))
    parts.append((p3, l3, 3))
    # 4: large scales in the frustum, covering several tiles
    parts.append(gaussians_in_camera(rng, 5, (2.0, 6.0), (-0.4, 0.4), (-0.3, 0.3),
                                     (math.log(0.8), math.log(2.5))) + (4,))
    # 5: far and tiny: the 2D covariance is mostly eps2d, compensation near 0
    parts.append(gaussians_in_camera(rng, 2, (50.0, 200.0), (-0.3, 0.3), (-0.3, 0.3),
                                     (math.log(0.005), math.log(0.02))) + (5,))
    p_cam = np.concatenate([p[0] for p in parts])
    log_scales = np.concatenate([p[1] for p in parts])
    group = np.concatenate([np.full(len(p[0]), p[2]) for p in parts])
    n = len(p_cam)
    quats = rng.normal(size=(n, 4)) * rng.uniform(0.5, 2.0, (n, 1))
    opacities = sigmoid(rng.normal(0.0, 2.0, n))
    opacities[[3, 11]] = [0.002, 0.003]  # in-frustum ones below 1/255 (culled by radii_cuda)
    perm = rng.permutation(n)
    viewmat, k = camera(**PIN_CAM)
    return dict(
        means=to_world(p_cam[perm], viewmat), quats=quats[perm].astype(np.float32),
        log_scales=log_scales[perm].astype(np.float32),
        scales=np.exp(log_scales[perm]).astype(np.float32),
        opacities=opacities[perm].astype(np.float32), group=group[perm].astype(np.int32),
        viewmat=viewmat, K=k)


def radii_cuda_port(means_cam, covars2d, means2d, opacities, compensations, width, height):
    """ProjectionEWA3DGSFused.cu's culling and radii, with opacities given and radius_clip 0.

    Differs from _torch_impl._fully_fused_projection in: culling z < near / z > far (the torch
    reference keeps near < z < far), det(blurred cov2d) <= 0 culled (the torch reference clamps
    det to 1e-10 first, so never culls on it), opacity (times compensation in antialiased mode)
    < 1/255 culled, and the extent: min(3.33, sqrt(2 ln(opacity / (1/255)))) instead of 3.33.
    Also returns the un-ceiled extents for the margin check.
    """
    f32 = np.float32
    radii = np.zeros((len(means_cam), 2), np.int32)
    raw = np.full((len(means_cam), 2), np.nan, np.float32)
    for i in range(len(means_cam)):
        z = means_cam[i, 2]
        if z < f32(NEAR) or z > f32(FAR):
            continue
        c = covars2d[i].astype(np.float32)
        c00, c11 = c[0, 0] + f32(EPS2D), c[1, 1] + f32(EPS2D)
        det_orig = c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0]
        det = c00 * c11 - c[0, 1] * c[1, 0]
        if det <= 0:
            continue
        comp = np.sqrt(max(f32(0), det_orig / det))
        op = opacities[i] * (comp if compensations is not None else f32(1))
        if op < ALPHA_THRESHOLD:
            continue
        extend = min(f32(3.33), np.sqrt(f32(2) * np.log(f32(op / ALPHA_THRESHOLD))))
        rx, ry = extend * np.sqrt(c00), extend * np.sqrt(c11)
        raw[i] = rx, ry
        rx, ry = np.ceil(rx), np.ceil(ry)
        if rx <= 0 and ry <= 0:
            continue
        mx, my = means2d[i]
        if mx + rx <= 0 or mx - rx >= width or my + ry <= 0 or my - ry >= height:
            continue
        radii[i] = rx, ry
    return radii, raw


def assert_margin(what, values, targets, margin):
    """Every value at least margin away from every target (nan values are skipped)."""
    v = np.asarray(values, np.float64).reshape(-1, 1)
    v = v[~np.isnan(v[:, 0])]
    if len(v) == 0:
        return
    d = np.abs(v - np.asarray(targets, np.float64).reshape(1, -1)).min()
    assert d > margin, f"{what}: a value lies {d:.3g} from a decision boundary (< {margin})"


def assert_integer_margin(what, values, margin):
    v = np.asarray(values, np.float64).reshape(-1)
    v = v[~np.isnan(v)]
    d = np.abs(v - np.round(v)).min() if len(v) else 1.0
    assert d > margin, f"{what}: a value lies {d:.3g} from an integer (< {margin})"


def projection_margins(scene, means_cam, covars2d, means2d, radii, raw_cuda, radii_cuda,
                       width, height):
    k = scene["K"]
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    z = means_cam[:, 2]
    front = z > 0
    # FOV clamp of the Jacobian (_persp_proj / persp_proj)
    lim_x = [-(cx / fx + 0.3 * 0.5 * width / fx), (width - cx) / fx + 0.3 * 0.5 * width / fx]
    lim_y = [-(cy / fy + 0.3 * 0.5 * height / fy), (height - cy) / fy + 0.3 * 0.5 * height / fy]
    assert_margin("x/z vs FOV clamp", (means_cam[front, 0] / z[front]), lim_x, 1e-4)
    assert_margin("y/z vs FOV clamp", (means_cam[front, 1] / z[front]), lim_y, 1e-4)
    assert_margin("depth vs near plane", z, [NEAR], 1e-4)
    kept = front & (z > NEAR)
    for name, r, raw in (("torch", None, None), ("cuda", radii_cuda, raw_cuda)):
        if raw is None:
            raw = 3.33 * np.sqrt(covars2d[:, [0, 1], [0, 1]] + EPS2D)
            raw[~kept] = np.nan
        assert_integer_margin(f"{name} radius before ceil", raw, 2e-4)
        rr = np.ceil(raw)
        for axis, size in ((0, width), (1, height)):
            assert_margin(f"{name} frustum test", means2d[:, axis] + rr[:, axis], [0.0], 1e-3)
            assert_margin(f"{name} frustum test", means2d[:, axis] - rr[:, axis], [size], 1e-3)
    vis = radii[:, 0] > 0
    for axis in (0, 1):
        lo = means2d[vis, axis] / TILE - radii[vis, axis] / TILE
        hi = means2d[vis, axis] / TILE + radii[vis, axis] / TILE
        assert_integer_margin("tile floor/ceil", np.concatenate([lo, hi]), 1e-5)


def project(ti, scene, antialiased, dtype):
    """The torch reference on the scene's (float32) inputs, computed in dtype."""
    t = {k: torch.from_numpy(v).to(dtype) for k, v in scene.items() if v.dtype == np.float32}
    means = t["means"].requires_grad_(True)
    quats = t["quats"].requires_grad_(True)
    scales = t["scales"].requires_grad_(True)
    viewmats, ks = t["viewmat"][None], t["K"][None]
    covars, _ = ti._quat_scale_to_covar_preci(quats, scales, compute_preci=False)
    radii, means2d, depths, conics, comps = ti._fully_fused_projection(
        means, covars, viewmats, ks, PIN_W, PIN_H, eps2d=EPS2D, near_plane=NEAR, far_plane=FAR,
        calc_compensations=antialiased, camera_model="pinhole")
    means_c, covars_c = ti._world_to_cam(means, covars, viewmats)
    _, covars2d = ti._persp_proj(means_c, covars_c, ks, PIN_W, PIN_H)
    comps = comps[0] if antialiased else None
    return (means, quats, scales, covars, radii[0], means2d[0], depths[0], conics[0], comps,
            means_c[0], covars_c[0], covars2d[0])


def projection_case(ti, name, scene, antialiased, seed):
    """Computed in float64 from the float32 inputs and stored as float32, so the stored
    values carry only the final rounding; the float32 forward must give the same radii."""
    rng = np.random.default_rng(seed)
    (means, quats, scales, covars, radii, means2d, depths, conics, comps, means_c, covars_c,
     covars2d) = project(ti, scene, antialiased, torch.float64)
    radii32, means2d32 = project(ti, scene, antialiased, torch.float32)[4:6]
    assert torch.equal(radii, radii32), "float32 and float64 radii differ"
    assert radii.dtype == torch.int32 and radii.shape == (len(means), 2)
    vis = radii[:, 0] > 0
    assert torch.allclose(means2d[vis].float(), means2d32[vis].detach(), rtol=1e-5, atol=1e-3)
    assert torch.equal(vis, radii[:, 1] > 0)

    mask = vis.double()
    cot = {"v_means2d": rng.normal(size=(len(vis), 2)),
           "v_depths": rng.normal(size=len(vis)),
           "v_conics": rng.normal(size=(len(vis), 3))}
    if antialiased:
        cot["v_compensations"] = rng.normal(size=len(vis))
    # float32 values (as stored), applied in float64
    cot = {k: torch.from_numpy(v.astype(np.float32)).double()
           * (mask if v.ndim == 1 else mask[:, None])
           for k, v in cot.items()}
    loss = ((cot["v_means2d"] * means2d).sum() + (cot["v_depths"] * depths).sum()
            + (cot["v_conics"] * conics).sum())
    if antialiased:
        loss = loss + (cot["v_compensations"] * comps).sum()
    loss.backward()
    grads = {"grad_means": means.grad, "grad_quats": quats.grad, "grad_scales": scales.grad,
             "grad_log_scales": scales.grad * scales.detach()}
    for k, g in grads.items():
        assert torch.isfinite(g).all(), k
        assert (g[~vis] == 0).all(), k

    n = as_numpy
    radii_cuda, raw_cuda = radii_cuda_port(
        n(means_c), n(covars2d), n(means2d), scene["opacities"],
        n(comps) if antialiased else None, PIN_W, PIN_H)
    projection_margins(scene, n(means_c), n(covars2d), n(means2d), n(radii), raw_cuda,
                       radii_cuda, PIN_W, PIN_H)
    out = dict(scene)
    out.update(covars=n(covars), means_cam=n(means_c), covars_cam=n(covars_c),
               covars2d=n(covars2d), radii=n(radii), means2d=n(means2d), depths=n(depths),
               conics=n(conics), radii_cuda=radii_cuda)
    if antialiased:
        out["compensations"] = n(comps)
    out.update({k: n(v) for k, v in cot.items()})
    out.update({k: n(v) for k, v in grads.items()})
    meta = {"width": PIN_W, "height": PIN_H, "eps2d": EPS2D, "near_plane": NEAR,
            "far_plane": FAR, "camera_model": "pinhole", "calc_compensations": antialiased,
            "rasterize_mode": "antialiased" if antialiased else "classic",
            "n_visible": int(vis.sum()), "n_visible_cuda": int((radii_cuda[:, 0] > 0).sum())}
    write(name, out, meta, seed)
    return out


# ---------------------------------------------------------------------------------------------
# tile intersection

def isect(ti, means2d, radii, depths, width, height):
    tw, th = math.ceil(width / TILE), math.ceil(height / TILE)
    tiles_per_gauss, isect_ids, flatten_ids = ti._isect_tiles(
        torch.from_numpy(means2d)[None], torch.from_numpy(radii)[None],
        torch.from_numpy(depths)[None], TILE, tw, th, sort=True)
    offsets = ti._isect_offset_encode(isect_ids, 1, tw, th)
    assert isect_ids.dtype == torch.int64 and flatten_ids.dtype == torch.int32
    assert offsets.shape == (1, th, tw) and offsets.dtype == torch.int32
    ids = isect_ids.numpy()
    return dict(tiles_per_gauss=tiles_per_gauss[0].numpy().astype(np.int32), isect_ids=ids,
                isect_ids_hi=(ids >> 32).astype(np.int32),
                isect_ids_lo=(ids & 0xFFFFFFFF).astype(np.uint32).view(np.int32),
                flatten_ids=flatten_ids.numpy(), isect_offsets=offsets[0].numpy()), tw, th


def isect_case(ti, name, proj, seed):
    out, tw, th = isect(ti, proj["means2d"], proj["radii"], proj["depths"], PIN_W, PIN_H)
    assert out["tiles_per_gauss"].sum() == len(out["isect_ids"])
    lo = out["isect_ids_lo"].view(np.float32)
    assert np.array_equal(lo, proj["depths"][out["flatten_ids"]])
    tensors = {"means2d": proj["means2d"], "radii": proj["radii"], "depths": proj["depths"]}
    tensors.update(out)
    meta = {"width": PIN_W, "height": PIN_H, "tile_size": TILE, "tile_width": tw,
            "tile_height": th, "n_isects": len(out["isect_ids"]), "n_images": 1,
            "tile_n_bits": (tw * th).bit_length(), "image_n_bits": (1).bit_length()}
    write(name, tensors, meta, seed)


# ---------------------------------------------------------------------------------------------
# spherical harmonics

def sh_case(ti, degree, seed, n=32):
    rng = np.random.default_rng(seed)
    k = (degree + 1) ** 2
    dirs = rng.normal(size=(n, 3)) * rng.uniform(0.3, 3.0, (n, 1))
    dirs[0] *= 1e-3  # short vectors are normalised too
    # float32 inputs, evaluated in float64 like the projection cases
    dirs_t = torch.from_numpy(dirs.astype(np.float32)).double().requires_grad_(True)
    coeffs = (rng.normal(size=(n, k, 3)) * 0.5).astype(np.float32)
    coeffs_t = torch.from_numpy(coeffs).double().requires_grad_(True)
    colors = ti._spherical_harmonics(degree, dirs_t, coeffs_t)
    v_colors = torch.from_numpy(rng.normal(size=(n, 3)).astype(np.float32)).double()
    (colors * v_colors).sum().backward()
    n_ = as_numpy
    tensors = {"dirs": n_(dirs_t), "coeffs": n_(coeffs_t), "colors": n_(colors),
               "colors_rendered": n_(torch.clamp_min(colors + 0.5, 0.0)),
               "v_colors": n_(v_colors), "grad_coeffs": n_(coeffs_t.grad),
               # degree 0 does not depend on dirs: autograd leaves no gradient
               "grad_dirs": n_(torch.zeros_like(dirs_t) if dirs_t.grad is None else dirs_t.grad)}
    write(f"sh_{degree}", tensors, {"sh_degree": degree, "num_coeffs": k}, seed)


# ---------------------------------------------------------------------------------------------
# rasterization

RAS_W, RAS_H = 32, 24
RAS_CAM = dict(axis=(-0.2, 0.9, 0.1), angle=0.35, t=(-0.3, 0.2, 0.5),
               fx=30.0, fy=28.0, cx=15.4, cy=12.6)


def raster_scene(seed):
    rng = np.random.default_rng(seed)
    p0, l0 = gaussians_in_camera(rng, 10, (2.0, 6.0), (-0.45, 0.45), (-0.4, 0.4),
                                 (math.log(0.05), math.log(0.35)))
    # Gaussian 0 (opacity 0.9999) centred 0.01 px from pixel (7, 5)'s centre: alpha clamps there
    c = RAS_CAM
    p0[0] = 2.3 * np.array([(7.51 - c["cx"]) / c["fx"], (5.505 - c["cy"]) / c["fy"], 1.0])
    # a stack of opaque Gaussians in front of each other: transmittance ends (T <= 1e-4)
    zc = np.array([2.0, 2.6, 3.1, 3.7, 4.2])
    uc = 0.12 + rng.uniform(-0.03, 0.03, 5)
    vc = -0.05 + rng.uniform(-0.03, 0.03, 5)
    p1 = np.stack([uc * zc, vc * zc, zc], 1)
    l1 = np.log(0.12 * zc)[:, None] + rng.uniform(-0.2, 0.2, (5, 3))
    p2, l2 = gaussians_in_camera(rng, 1, (5.0, 5.0), (-0.2, -0.2), (0.1, 0.1),
                                 (math.log(0.6), math.log(0.9)))
    p_cam = np.concatenate([p0, p1, p2])
    log_scales = np.concatenate([l0, l1, l2])
    n = len(p_cam)
    opac = sigmoid(rng.normal(0.0, 1.0, n))
    opac[10:15] = [0.97, 0.985, 0.99, 0.995, 0.96]
    opac[0], opac[1] = 0.9999, 0.01  # clamped at 0.999 near its centre; mostly below 1/255
    quats = rng.normal(size=(n, 4))
    colors = rng.uniform(0.0, 1.0, (n, 3))
    perm = rng.permutation(n)
    viewmat, k = camera(**RAS_CAM)
    return dict(means=to_world(p_cam[perm], viewmat), quats=quats[perm].astype(np.float32),
                scales=np.exp(log_scales[perm]).astype(np.float32),
                opacities=opac[perm].astype(np.float32), colors=colors[perm].astype(np.float32),
                backgrounds=np.array([0.1, 0.2, 0.3], np.float32), viewmat=viewmat, K=k)


def rasterize_port(means2d, conics, colors, opacities, backgrounds, width, height,
                   isect_offsets, flatten_ids):
    """RasterizeToPixels3DGSFwd.cu in torch, per tile, front to back in flatten_ids order.

    Per pixel: sigma = 0.5 (a dx^2 + c dy^2) + b dx dy with (dx, dy) = mean - pixel centre;
    alpha = min(0.999, o exp(-sigma)); a Gaussian is skipped if sigma < 0 or alpha < 1/255;
    if T (1 - alpha) <= 1e-4 the pixel stops BEFORE that Gaussian (it is not composited);
    else colour += c alpha T, T *= 1 - alpha. render_alphas = 1 - T, colour += T background.
    The skip / stop decisions are made without gradient, as the CUDA backward does.
    """
    th, tw = isect_offsets.shape
    ends = list(isect_offsets.reshape(-1)[1:]) + [len(flatten_ids)]
    rows_c, rows_a = [], []
    margins = {"alpha_thr": [], "alpha_clamp": [], "t_stop": []}
    for ty in range(th):
        tiles_c, tiles_a = [], []
        for tx in range(tw):
            tid = ty * tw + tx
            ids = torch.from_numpy(flatten_ids[isect_offsets.reshape(-1)[tid]:ends[tid]]).long()
            i0, i1 = ty * TILE, min(height, (ty + 1) * TILE)
            j0, j1 = tx * TILE, min(width, (tx + 1) * TILE)
            ii, jj = torch.meshgrid(torch.arange(i0, i1), torch.arange(j0, j1), indexing="ij")
            pix = torch.stack([jj.reshape(-1), ii.reshape(-1)], 1).float() + 0.5  # [P, 2]
            d = means2d[ids][None] - pix[:, None]  # [P, L, 2]
            cn = conics[ids][None]
            sigma = (0.5 * (cn[..., 0] * d[..., 0] ** 2 + cn[..., 2] * d[..., 1] ** 2)
                     + cn[..., 1] * d[..., 0] * d[..., 1])
            raw = opacities[ids][None] * torch.exp(-sigma)
            alpha = torch.clamp_max(raw, 0.999)
            with torch.no_grad():
                a_np, s_np = alpha.numpy(), sigma.numpy()
                keep = (s_np >= 0) & (a_np >= ALPHA_THRESHOLD)
                use = np.zeros_like(keep)
                t_run = np.ones(len(pix), np.float32)
                active = np.ones(len(pix), bool)
                raw_np = raw.numpy()
                for k in range(len(ids)):
                    # the pairs the kernel evaluates: pixels not yet done
                    margins["alpha_thr"].append(raw_np[active & (s_np[:, k] >= 0), k])
                    margins["alpha_clamp"].append(raw_np[active, k])
                    cand = active & keep[:, k]
                    next_t = t_run * (np.float32(1) - a_np[:, k])
                    margins["t_stop"].append(next_t[cand])
                    stop = cand & (next_t <= np.float32(1e-4))
                    active &= ~stop
                    use[:, k] = cand & ~stop
                    t_run = np.where(use[:, k], next_t, t_run)
            a = alpha * torch.from_numpy(use).float()
            one_minus = 1.0 - a
            t_excl = torch.cat([torch.ones(len(pix), 1), torch.cumprod(one_minus, 1)[:, :-1]], 1)
            t_final = torch.prod(one_minus, 1) if len(ids) else torch.ones(len(pix))
            c = (a * t_excl) @ colors[ids] if len(ids) else torch.zeros(len(pix), 3)
            c = c + t_final[:, None] * backgrounds[None]
            tiles_c.append(c.reshape(i1 - i0, j1 - j0, 3))
            tiles_a.append((1.0 - t_final).reshape(i1 - i0, j1 - j0, 1))
        rows_c.append(torch.cat(tiles_c, 1))
        rows_a.append(torch.cat(tiles_a, 1))
    margins = {k: np.concatenate([x.reshape(-1) for x in v]) for k, v in margins.items()}
    return torch.cat(rows_c, 0), torch.cat(rows_a, 0), margins


def check_raster_naive(tiles, render_c, render_a, v_c, v_a, leaves):
    """rasterize_port against a plain per-pixel loop in float64 (forward and autograd)."""
    d = torch.float64
    x = {k: torch.tensor(v.detach().numpy(), dtype=d, requires_grad=True)
         for k, v in leaves.items()}
    offs = list(tiles["isect_offsets"].reshape(-1)) + [len(tiles["flatten_ids"])]
    lists = [tiles["flatten_ids"][offs[i]:offs[i + 1]] for i in range(len(offs) - 1)]
    tw = tiles["isect_offsets"].shape[1]
    img, alp = [], []
    for i in range(RAS_H):
        for j in range(RAS_W):
            t_, c = torch.ones((), dtype=d), torch.zeros(3, dtype=d)
            for g in lists[(i // TILE) * tw + j // TILE]:
                dx, dy = x["means2d"][g, 0] - (j + 0.5), x["means2d"][g, 1] - (i + 0.5)
                cn = x["conics"][g]
                sigma = 0.5 * (cn[0] * dx * dx + cn[2] * dy * dy) + cn[1] * dx * dy
                a = torch.clamp_max(x["opacities"][g] * torch.exp(-sigma), 0.999)
                if sigma < 0 or a < 1.0 / 255.0:
                    continue
                if t_ * (1 - a) <= 1e-4:
                    break
                c, t_ = c + x["colors"][g] * a * t_, t_ * (1 - a)
            img.append(c + t_ * x["backgrounds"])
            alp.append(1 - t_)
    img = torch.stack(img).reshape(RAS_H, RAS_W, 3)
    alp = torch.stack(alp).reshape(RAS_H, RAS_W, 1)
    assert np.abs(img.detach().numpy() - render_c.detach().numpy()).max() < 1e-5
    assert np.abs(alp.detach().numpy() - render_a.detach().numpy()).max() < 1e-5
    ((img * v_c.double()).sum() + (alp * v_a.double()).sum()).backward()
    for k, leaf in leaves.items():
        ref = x[k].grad.numpy()
        err = np.abs(ref - leaf.grad.numpy()).max() / max(1.0, np.abs(ref).max())
        assert err < 1e-5, (k, err)


def raster_case(ti, name, seed):
    scene = raster_scene(seed)
    t = {k: torch.from_numpy(v) for k, v in scene.items()}
    covars, _ = ti._quat_scale_to_covar_preci(t["quats"], t["scales"], compute_preci=False)
    radii, means2d, depths, conics, _ = ti._fully_fused_projection(
        t["means"], covars, t["viewmat"][None], t["K"][None], RAS_W, RAS_H, eps2d=EPS2D,
        near_plane=NEAR, far_plane=FAR)
    radii, means2d, depths, conics = (x[0].numpy() for x in (radii, means2d, depths, conics))
    assert (radii > 0).all(), "every raster Gaussian should be visible"
    tiles, tw, th = isect(ti, means2d, radii, depths, RAS_W, RAS_H)
    for axis in (0, 1):
        edges = np.concatenate([means2d[:, axis] - radii[:, axis],
                                means2d[:, axis] + radii[:, axis]])
        assert_integer_margin("raster tile floor/ceil", edges / TILE, 1e-5)

    m2 = torch.from_numpy(means2d).requires_grad_(True)
    cn = torch.from_numpy(conics).requires_grad_(True)
    col = t["colors"].clone().requires_grad_(True)
    op = t["opacities"].clone().requires_grad_(True)
    bg = t["backgrounds"].clone().requires_grad_(True)
    render_c, render_a, margins = rasterize_port(
        m2, cn, col, op, bg, RAS_W, RAS_H, tiles["isect_offsets"], tiles["flatten_ids"])
    assert_margin("alpha vs 1/255 (relative)", margins["alpha_thr"] / ALPHA_THRESHOLD, [1.0], 1e-5)
    assert_margin("alpha vs 0.999 clamp", margins["alpha_clamp"], [0.999], 1e-5)
    assert_margin("T vs 1e-4 (relative)", margins["t_stop"] / 1e-4, [1.0], 1e-4)
    n_stop = int((margins["t_stop"] <= 1e-4).sum())
    n_clamp = int((margins["alpha_clamp"] > 0.999).sum())
    assert n_stop > 0 and n_clamp > 0, (n_stop, n_clamp)
    rng = np.random.default_rng(seed + 1)
    v_c = torch.from_numpy(rng.normal(size=(RAS_H, RAS_W, 3)).astype(np.float32))
    v_a = torch.from_numpy(rng.normal(size=(RAS_H, RAS_W, 1)).astype(np.float32))
    ((render_c * v_c).sum() + (render_a * v_a).sum()).backward()
    check_raster_naive(tiles, render_c, render_a, v_c, v_a,
                       {"means2d": m2, "conics": cn, "colors": col, "opacities": op,
                        "backgrounds": bg})
    n = as_numpy
    tensors = {k: v for k, v in scene.items()}
    tensors.update(means2d=means2d, conics=conics, radii=radii, depths=depths,
                   flatten_ids=tiles["flatten_ids"], isect_offsets=tiles["isect_offsets"],
                   render_colors=n(render_c), render_alphas=n(render_a),
                   v_render_colors=n(v_c), v_render_alphas=n(v_a), grad_means2d=n(m2.grad),
                   grad_conics=n(cn.grad), grad_colors=n(col.grad), grad_opacities=n(op.grad),
                   grad_backgrounds=n(bg.grad))
    for k, v in tensors.items():
        assert np.isfinite(v).all(), k
    meta = {"width": RAS_W, "height": RAS_H, "tile_size": TILE, "tile_width": tw,
            "tile_height": th, "n_isects": len(tiles["flatten_ids"]), "eps2d": EPS2D,
            "near_plane": NEAR, "far_plane": FAR, "alpha_threshold": "1/255",
            "alpha_max": 0.999, "transmittance_min": 1e-4,
            "render": "rasterize_port (torch transcription of gsplat 1.5.3 "
                      "RasterizeToPixels3DGSFwd.cu); projection and tiles: gsplat _torch_impl",
            "n_pixels_stopped": n_stop, "n_pairs_clamped": n_clamp}
    write(name, tensors, meta, seed)


# ---------------------------------------------------------------------------------------------

def write(name, tensors, meta, seed):
    arrays = {}
    for k, v in tensors.items():
        v = np.ascontiguousarray(v)
        if v.dtype.kind == "f":
            v = v.astype(np.float32)
        elif v.dtype != np.int64:
            v = v.astype(np.int32)
        arrays[k] = v
    meta = {k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in meta.items()}
    meta.update(gsplat_version=GSPLAT_VERSION, torch_version=torch.__version__.split("+")[0],
                seed=str(seed), generator="tools/splat_fixtures.py")
    path = os.path.join(OUT, f"{name}.safetensors")
    save_sorted(arrays, path, meta)
    back = load_file(path)
    assert back.keys() == arrays.keys()
    for k in arrays:
        assert back[k].dtype == arrays[k].dtype and np.array_equal(back[k], arrays[k]), k
    with safe_open(path, "np") as f:
        assert f.metadata() == meta
    size = os.path.getsize(path)
    assert size < 200_000, (name, size)
    print(f"{name}.safetensors ({size} B) {meta}")
    for k, v in arrays.items():
        print(f"  {k} {v.dtype} {list(v.shape)}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="*", help="file stems to (re)write; default all")
    args = ap.parse_args()
    want = lambda s: not args.only or s in args.only  # noqa: E731
    torch.set_num_threads(1)
    torch.manual_seed(0)
    os.makedirs(OUT, exist_ok=True)
    ti = load_torch_impl()
    scene = pinhole_scene(SEED)
    proj = projection_case(ti, "projection_pinhole", scene, False, SEED + 1)
    if want("projection_antialiased"):
        projection_case(ti, "projection_antialiased", scene, True, SEED + 2)
    if want("isect_pinhole"):
        isect_case(ti, "isect_pinhole", proj, SEED + 3)
    for d in range(4):
        if want(f"sh_{d}"):
            sh_case(ti, d, SEED + 10 + d)
    if want("raster_small"):
        raster_case(ti, "raster_small", SEED + 20)


if __name__ == "__main__":
    main()
