//! Bundle adjustment after SIM-Sync: the poses and the fused points refined
//! on the tracks' reprojection error alone (Levenberg-Marquardt on the
//! reduced camera system, Huber-robust), with SIM-Sync's solution as the
//! start.
//!
//! Why: SIM-Sync aligns each frame's lifted 3D points, so an error of a
//! learned depth map that is not a similarity (a smooth bias across the
//! image tilts surfaces, noise blurs them) goes straight into the poses.
//! The tracks themselves are exact to a fraction of a pixel; reprojection
//! uses only their directions, and the depth only through the start. With
//! sensor depth the two agree and refinement changes little. XM and the
//! SIM-Sync authors suggest the same local refinement after the global,
//! certifiable solve.
//!
//! With guessed intrinsics ([`RefineOptions::refine_focal`]) one focal
//! length shared by every frame is refined too, as COLMAP's mapper does for
//! an unknown camera: a focal off by a fifth bends the whole trajectory
//! (measured on a real phone video: 7° of rotation error against COLMAP).
//! It enters as one scale `s` of every projection, `s (x/z, y/z)`, so the
//! focal becomes `s · focal_px` and the observations' normalised points
//! divide by `s`. In the reduced camera system it is one more row, dense
//! against every camera.

use std::collections::HashMap;

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use glam::{DMat3, DQuat, DVec2, DVec3};

use super::simsync::FrameObservations;
use crate::geometry::Pose;

/// How the refinement runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineOptions {
    /// Residuals beyond this many pixels are down-weighted (Huber).
    pub huber_px: f64,
    /// Focal length in pixels: converts `huber_px` to normalised units.
    pub focal_px: f64,
    /// Levenberg-Marquardt iterations at most, per round.
    pub iterations: usize,
    /// Rounds: after each, observations whose residual exceeds `inlier_px`
    /// are dropped (tracks that slid at an occlusion), and the next round
    /// starts from the refined solution.
    pub rounds: usize,
    /// The residual, in pixels, above which an observation is an outlier
    /// after a round.
    pub inlier_px: f64,
    /// Refine one focal length shared by every frame (the intrinsics were
    /// guessed); the result is [`RefineReport::focal_scale`].
    pub refine_focal: bool,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            huber_px: 1.0,
            focal_px: 500.0,
            iterations: 20,
            rounds: 3,
            inlier_px: 2.0,
            refine_focal: false,
        }
    }
}

/// What the refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineReport {
    /// RMS reprojection error in pixels before and after.
    pub rms_px: (f64, f64),
    /// Iterations run, over all rounds.
    pub iterations: usize,
    /// Observations used in the first round and in the last.
    pub observations: (usize, usize),
    /// The refined focal length over `focal_px` (1 unless
    /// [`RefineOptions::refine_focal`]). The returned poses and points are
    /// those of a camera with this focal: an observation's normalised point
    /// `n` is `n / focal_scale` there.
    pub focal_scale: f64,
}

/// One observation: frame slot, point slot, undistorted normalised image point.
struct Obs {
    frame: usize,
    point: usize,
    n: DVec2,
}

/// Refines camera-to-world `poses` of the `frames` (indices into `obs`) and
/// the world `points` (track id, position) on the reprojection error of the
/// lifted observations `obs` (their direction only: `(x/z, y/z)`). The first
/// frame stays fixed. Returns the refined poses and points (for the
/// refined focal, when it is refined).
pub fn bundle_adjust(
    obs: &[FrameObservations],
    frames: &[usize],
    poses: &[Pose],
    points: &[(u32, DVec3)],
    options: &RefineOptions,
) -> (Vec<Pose>, Vec<DVec3>, RefineReport) {
    let slot: HashMap<u32, usize> = points.iter().enumerate().map(|(i, p)| (p.0, i)).collect();
    let mut list = Vec::new();
    for (k, &f) in frames.iter().enumerate() {
        for (p, &track) in obs[f].points.iter().zip(&obs[f].tracks) {
            if let Some(&point) = slot.get(&track) {
                if p.z > 0.0 {
                    list.push(Obs {
                        frame: k,
                        point,
                        n: DVec2::new(p.x / p.z, p.y / p.z),
                    });
                }
            }
        }
    }
    keep_constrained(&mut list, points.len());
    // World-to-camera: p_c = R X + t.
    let mut cams: Vec<(DMat3, DVec3)> = poses
        .iter()
        .map(|p| {
            let r = p.rotation.transpose();
            (r, -(r * p.translation))
        })
        .collect();
    let mut xs: Vec<DVec3> = points.iter().map(|p| p.1).collect();
    let delta = options.huber_px / options.focal_px;
    let mut report = RefineReport {
        observations: (list.len(), list.len()),
        focal_scale: 1.0,
        ..Default::default()
    };
    // In pixels of the focal the residual is measured with (`s · focal_px`).
    let rms = |list: &[Obs], cams: &[(DMat3, DVec3)], xs: &[DVec3], s: f64| {
        let sq: f64 = list
            .iter()
            .map(|o| residual(&cams[o.frame], xs[o.point], o.n, s).length_squared())
            .sum();
        (sq / list.len().max(1) as f64).sqrt() * options.focal_px
    };
    let mut s = 1.0;
    let start = rms(&list, &cams, &xs, s);
    report.rms_px = (start, start);
    if cams.len() < 2 || list.is_empty() {
        return (poses.to_vec(), xs, report);
    }
    for round in 0..options.rounds.max(1) {
        if round > 0 {
            let limit = options.inlier_px / options.focal_px;
            list.retain(|o| residual(&cams[o.frame], xs[o.point], o.n, s).length() <= limit);
            keep_constrained(&mut list, points.len());
        }
        let focal = options.refine_focal.then_some(&mut s);
        report.iterations +=
            levenberg_marquardt(&list, &mut cams, &mut xs, focal, delta, options.iterations);
    }
    report.observations.1 = list.len();
    report.rms_px.1 = rms(&list, &cams, &xs, s);
    report.focal_scale = s;
    let refined = cams
        .iter()
        .map(|(r, t)| Pose {
            rotation: r.transpose(),
            translation: -(r.transpose() * *t),
        })
        .collect();
    (refined, xs, report)
}

/// Levenberg-Marquardt on `list` from `cams`, `xs` and, when given, the
/// focal scale (updated in place); returns the iterations run.
fn levenberg_marquardt(
    list: &[Obs],
    cams: &mut Vec<(DMat3, DVec3)>,
    xs: &mut Vec<DVec3>,
    mut focal: Option<&mut f64>,
    delta: f64,
    iterations: usize,
) -> usize {
    let cost = |cams: &[(DMat3, DVec3)], xs: &[DVec3], s: f64| -> f64 {
        let mut c = 0.0;
        for o in list {
            let e = residual(&cams[o.frame], xs[o.point], o.n, s).length();
            c += if e <= delta {
                0.5 * e * e
            } else {
                delta * (e - 0.5 * delta)
            };
        }
        c
    };
    let mut s = focal.as_deref().copied().unwrap_or(1.0);
    let mut current = cost(cams, xs, s);
    let nc = cams.len();
    // Observations grouped by point, for the Schur complement.
    let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); xs.len()];
    for (i, o) in list.iter().enumerate() {
        by_point[o.point].push(i);
    }
    let mut lambda = 1e-4;
    for it in 0..iterations {
        let sys = normal_equations(list, cams, xs, s, focal.is_some(), nc, delta);
        let mut improved = false;
        while lambda < 1e8 {
            let Some((dc, dx, ds)) = solve(&sys, list, &by_point, nc, lambda) else {
                lambda *= 10.0;
                continue;
            };
            let new_cams: Vec<(DMat3, DVec3)> = cams
                .iter()
                .zip(&dc)
                .map(|((r, t), d)| {
                    let w = DMat3::from_quat(DQuat::from_scaled_axis(d[0]));
                    (w * *r, w * *t + d[1])
                })
                .collect();
            let new_xs: Vec<DVec3> = xs.iter().zip(&dx).map(|(x, d)| *x + *d).collect();
            let new_s = s + ds;
            // A focal scale at or below zero is a step through the singular
            // camera, never a better fit.
            if new_s <= 0.0 {
                lambda *= 4.0;
                continue;
            }
            let c = cost(&new_cams, &new_xs, new_s);
            if c < current {
                let gain = (current - c) / current.max(1e-300);
                *cams = new_cams;
                *xs = new_xs;
                s = new_s;
                if let Some(f) = focal.as_deref_mut() {
                    *f = s;
                }
                current = c;
                lambda = (lambda / 3.0).max(1e-9);
                improved = gain > 1e-7;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            return it + 1;
        }
    }
    iterations
}

/// Drops the observations of points seen in fewer than two frames: they
/// carry no constraint.
fn keep_constrained(list: &mut Vec<Obs>, points: usize) {
    let mut seen = vec![0usize; points];
    list.iter().for_each(|o| seen[o.point] += 1);
    list.retain(|o| seen[o.point] >= 2);
}

/// Projection residual (predicted − observed) of `x` in camera `cam`,
/// the projection scaled by the focal scale `s`.
fn residual(cam: &(DMat3, DVec3), x: DVec3, n: DVec2, s: f64) -> DVec2 {
    let p = cam.0 * x + cam.1;
    if p.z <= 1e-9 {
        return DVec2::splat(1.0);
    }
    DVec2::new(p.x / p.z, p.y / p.z) * s - n
}

type M6 = [[f64; 6]; 6];
type M63 = [[f64; 3]; 6];

/// The Gauss-Newton system's blocks: per camera `U` and `g_c`, per point
/// `V` and `g_p`, per observation `W = J_cᵀ w J_p`; with the focal scale
/// refined, its own `U_ff`, `g_f`, its coupling to each camera `U_cf` and
/// to each point `W_fp`.
struct System {
    u: Vec<M6>,
    gc: Vec<[f64; 6]>,
    v: Vec<DMat3>,
    gp: Vec<DVec3>,
    w: Vec<M63>,
    focal: Option<FocalBlocks>,
}

/// The focal scale's rows of the Gauss-Newton system.
struct FocalBlocks {
    uff: f64,
    gf: f64,
    ucf: Vec<[f64; 6]>,
    wf: Vec<DVec3>,
}

fn normal_equations(
    list: &[Obs],
    cams: &[(DMat3, DVec3)],
    xs: &[DVec3],
    scale: f64,
    refine_focal: bool,
    nc: usize,
    delta: f64,
) -> System {
    let mut s = System {
        u: vec![[[0.0; 6]; 6]; nc],
        gc: vec![[0.0; 6]; nc],
        v: vec![DMat3::ZERO; xs.len()],
        gp: vec![DVec3::ZERO; xs.len()],
        w: Vec::with_capacity(list.len()),
        focal: refine_focal.then(|| FocalBlocks {
            uff: 0.0,
            gf: 0.0,
            ucf: vec![[0.0; 6]; nc],
            wf: vec![DVec3::ZERO; xs.len()],
        }),
    };
    for o in list {
        let cam = &cams[o.frame];
        let p = cam.0 * xs[o.point] + cam.1;
        if p.z <= 1e-9 {
            s.w.push([[0.0; 3]; 6]);
            continue;
        }
        let proj = DVec2::new(p.x / p.z, p.y / p.z);
        let r = proj * scale - o.n;
        let e = r.length();
        let wt = if e <= delta { 1.0 } else { delta / e };
        let iz = scale / p.z;
        // d(s proj)/d(p_c), 2 x 3.
        let jp = [
            DVec3::new(iz, 0.0, -p.x * iz / p.z),
            DVec3::new(0.0, iz, -p.y * iz / p.z),
        ];
        // Camera: p_c' = exp(ω) p_c + δt, so d p_c = -[p_c]x ω + δt.
        // Row i of J_c: (jp_i · (-[p]x) , jp_i) = ((p × jp_i), jp_i).
        let jc: [[f64; 6]; 2] = std::array::from_fn(|i| {
            let a = p.cross(jp[i]);
            [a.x, a.y, a.z, jp[i].x, jp[i].y, jp[i].z]
        });
        // Point: d p_c = R dX, row i of J_x = Rᵀ jp_i.
        let jx: [DVec3; 2] = std::array::from_fn(|i| cam.0.transpose() * jp[i]);
        let rv = [r.x, r.y];
        let u = &mut s.u[o.frame];
        let g = &mut s.gc[o.frame];
        let mut wblock = [[0.0; 3]; 6];
        for i in 0..2 {
            for a in 0..6 {
                g[a] -= wt * jc[i][a] * rv[i];
                for b in 0..6 {
                    u[a][b] += wt * jc[i][a] * jc[i][b];
                }
                let jxa = jx[i].to_array();
                for b in 0..3 {
                    wblock[a][b] += wt * jc[i][a] * jxa[b];
                }
            }
            s.v[o.point] +=
                DMat3::from_cols(jx[i] * jx[i].x, jx[i] * jx[i].y, jx[i] * jx[i].z) * wt;
            s.gp[o.point] -= jx[i] * (wt * rv[i]);
            // d(s proj)/ds is the projection itself.
            if let Some(fb) = &mut s.focal {
                let js = [proj.x, proj.y][i];
                fb.uff += wt * js * js;
                fb.gf -= wt * js * rv[i];
                for (u, j) in fb.ucf[o.frame].iter_mut().zip(jc[i]) {
                    *u += wt * j * js;
                }
                fb.wf[o.point] += jx[i] * (wt * js);
            }
        }
        s.w.push(wblock);
    }
    s
}

/// A step: per camera (ω, δt), per point δX, the focal scale's.
type Step = (Vec<[DVec3; 2]>, Vec<DVec3>, f64);

/// The damped reduced camera system solved (camera 0 fixed), then the
/// points back-substituted; `None` where it is not positive definite.
fn solve(
    s: &System,
    list: &[Obs],
    by_point: &[Vec<usize>],
    nc: usize,
    lambda: f64,
) -> Option<Step> {
    let np = by_point.len();
    let damp3 = |m: DMat3| {
        let mut d = m;
        d.x_axis.x *= 1.0 + lambda;
        d.y_axis.y *= 1.0 + lambda;
        d.z_axis.z *= 1.0 + lambda;
        d.x_axis.x += 1e-12;
        d.y_axis.y += 1e-12;
        d.z_axis.z += 1e-12;
        d
    };
    let vinv: Vec<DMat3> = s.v.iter().map(|v| damp3(*v).inverse()).collect();
    // The reduced camera system S = U - W V⁻¹ Wᵀ, its lower triangle by 6x6
    // blocks of camera pairs (cameras 1.., camera 0 is fixed): a pair has a
    // block only where the two frames see a common point, so S is sparse
    // (banded for a video: tracks live within a chunk of frames) and a
    // sparse Cholesky keeps long videos linear rather than cubic in frames.
    let cams = 6 * (nc - 1);
    // The focal scale, when refined, is the last unknown.
    let dim = cams + usize::from(s.focal.is_some());
    // SipHash took a seventh of a long bundle adjustment here; the keys are
    // small integers, so the Fx hash is enough.
    let mut blocks: rustc_hash::FxHashMap<(usize, usize), M6> = Default::default();
    let mut rhs = Mat::<f64>::zeros(dim, 1);
    // The focal row: S_ff and S_fc (per camera 1..), before and after the
    // points are eliminated.
    let mut sff = 0.0;
    let mut sfc = vec![[0.0; 6]; nc];
    if let Some(fb) = &s.focal {
        sff = fb.uff * (1.0 + lambda) + 1e-12;
        rhs[(cams, 0)] = fb.gf;
        sfc.clone_from(&fb.ucf);
    }
    for k in 1..nc {
        let mut b = s.u[k];
        for (i, row) in b.iter_mut().enumerate() {
            row[i] = row[i] * (1.0 + lambda) + 1e-12;
            rhs[(6 * (k - 1) + i, 0)] = s.gc[k][i];
        }
        blocks.insert((k - 1, k - 1), b);
    }
    let mul63 = |w: &M63, m: DMat3| -> M63 {
        std::array::from_fn(|r| {
            let row = DVec3::from_array(w[r]);
            (m.transpose() * row).to_array()
        })
    };
    for (p, members) in by_point.iter().enumerate() {
        // W_kp V⁻¹ for each observation of p.
        let wv: Vec<M63> = members.iter().map(|&i| mul63(&s.w[i], vinv[p])).collect();
        // V⁻¹ W_fpᵀ: the focal's coupling through this point.
        let vwf = s.focal.as_ref().map(|fb| vinv[p] * fb.wf[p]);
        if let (Some(fb), Some(vwf)) = (&s.focal, vwf) {
            sff -= fb.wf[p].dot(vwf);
            rhs[(cams, 0)] -= vwf.dot(s.gp[p]);
        }
        for (ai, &i) in members.iter().enumerate() {
            let k = list[i].frame;
            if k == 0 {
                continue;
            }
            if let Some(vwf) = vwf {
                for (r, v) in sfc[k].iter_mut().enumerate() {
                    *v -= DVec3::from_array(s.w[i][r]).dot(vwf);
                }
            }
            let gp = s.gp[p].to_array();
            for r in 0..6 {
                let t: f64 = (0..3).map(|c| wv[ai][r][c] * gp[c]).sum();
                rhs[(6 * (k - 1) + r, 0)] -= t;
            }
            for &j in members {
                let l = list[j].frame;
                if l == 0 || l > k {
                    continue;
                }
                let wl = &s.w[j];
                let block = blocks.entry((k - 1, l - 1)).or_insert([[0.0; 6]; 6]);
                for (r, row) in block.iter_mut().enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        *v -= (0..3).map(|m| wv[ai][r][m] * wl[c][m]).sum::<f64>();
                    }
                }
            }
        }
    }
    let mut triplets = Vec::with_capacity(36 * blocks.len());
    for (&(k, l), block) in &blocks {
        for (r, row) in block.iter().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                // The lower triangle only: diagonal blocks above their diagonal are skipped.
                if k > l || r >= c {
                    triplets.push(Triplet::new(6 * k + r, 6 * l + c, v));
                }
            }
        }
    }
    if s.focal.is_some() {
        for (k, row) in sfc.iter().enumerate().skip(1) {
            for (r, &v) in row.iter().enumerate() {
                triplets.push(Triplet::new(cams, 6 * (k - 1) + r, v));
            }
        }
        triplets.push(Triplet::new(cams, cams, sff));
    }
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &triplets).ok()?;
    let llt = a.sp_cholesky(Side::Lower).ok()?;
    let d = llt.solve(&rhs);
    if d.col(0).iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut dc = vec![[DVec3::ZERO; 2]; nc];
    for (k, dk) in dc.iter_mut().enumerate().skip(1) {
        let o = 6 * (k - 1);
        *dk = [
            DVec3::new(d[(o, 0)], d[(o + 1, 0)], d[(o + 2, 0)]),
            DVec3::new(d[(o + 3, 0)], d[(o + 4, 0)], d[(o + 5, 0)]),
        ];
    }
    let ds = if s.focal.is_some() { d[(cams, 0)] } else { 0.0 };
    let mut dx = vec![DVec3::ZERO; np];
    for (p, members) in by_point.iter().enumerate() {
        let mut g = s.gp[p];
        if let Some(fb) = &s.focal {
            g -= fb.wf[p] * ds;
        }
        for &i in members {
            let step = dc[list[i].frame];
            let dcv = [
                step[0].x, step[0].y, step[0].z, step[1].x, step[1].y, step[1].z,
            ];
            for c in 0..3 {
                let t: f64 = (0..6).map(|r| s.w[i][r][c] * dcv[r]).sum();
                g[c] -= t;
            }
        }
        dx[p] = vinv[p] * g;
    }
    Some((dc, dx, ds))
}
