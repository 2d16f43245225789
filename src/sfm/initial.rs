//! The initial pair of an incremental reconstruction: the best-conditioned
//! pair among a spread of first frames and partners at growing distance,
//! its relative pose from the essential matrix, and its triangulated
//! tracks.

use glam::{DMat3, DVec2, DVec3};

use super::{homography, triangulate, two_view, Builder, SfmError, View};

/// A candidate initial pair.
struct Candidate {
    score: f64,
    pair: (usize, usize),
    /// Second view relative to the first.
    r: DMat3,
    t: DVec3,
    /// (track, point in the first, point in the second).
    shared: Vec<(u32, DVec2, DVec2)>,
    /// Which shared tracks triangulate under a good angle.
    good: Vec<bool>,
}

impl Builder<'_> {
    /// The shared tracks of frames `i` and `j`: (track, point in i, point in j).
    fn shared(&self, i: usize, j: usize) -> Vec<(u32, DVec2, DVec2)> {
        let mut in_j: Vec<(u32, DVec2)> = self.frames[j].clone();
        in_j.sort_by_key(|p| p.0);
        self.frames[i]
            .iter()
            .filter_map(|&(tr, a)| {
                in_j.binary_search_by_key(&tr, |p| p.0)
                    .ok()
                    .map(|k| (tr, a, in_j[k].1))
            })
            .collect()
    }

    /// Chooses the initial pair and triangulates it: over a spread of first
    /// frames, partners at growing distance while they share enough tracks.
    pub(super) fn initialise(&mut self) -> Result<(usize, usize), SfmError> {
        let t = self.frames.len();
        let min_shared = 30usize;
        let firsts: Vec<usize> = {
            let step = (t / 16).max(1);
            (0..t).step_by(step).collect()
        };
        // Pairs a homography explains nearly as well are kept apart: taken
        // only when no other pair qualifies. A plane seen with parallax
        // (a countertop under an object, precise tracks) is such a pair and
        // poses well; a pure rotation is too, but its triangulation angles
        // fail the score below. COLMAP likewise initialises from a planar
        // pair when the angles allow, and refuses only the panoramic one.
        let mut best: Option<Candidate> = None;
        let mut best_deferred: Option<Candidate> = None;
        let (mut tried, mut deferred) = (0, 0);
        for &i in &firsts {
            let mut gap = 1;
            while i + gap < t {
                let j = i + gap;
                gap = (gap * 3).div_ceil(2).max(gap + 1);
                let shared = self.shared(i, j);
                if shared.len() < min_shared {
                    break;
                }
                tried += 1;
                let a: Vec<DVec2> = shared.iter().map(|s| s.1).collect();
                let bb: Vec<DVec2> = shared.iter().map(|s| s.2).collect();
                let ransac = self.ransac(self.options.max_error_px, (i * t + j) as u64);
                let Some(fit) = two_view::ransac_essential(&a, &bb, &ransac) else {
                    continue;
                };
                if fit.count < min_shared {
                    continue;
                }
                let h = homography::homography_inliers(&a, &bb, &ransac);
                let planar = h as f64 > self.options.max_homography_ratio * fit.count as f64;
                deferred += usize::from(planar);
                let Some((r, tr, front)) = two_view::relative_pose(&fit.e, &a, &bb, &fit.inliers)
                else {
                    continue;
                };
                // Score: the inliers that triangulate under a good angle,
                // each counting up to 4° (more angle, better depth).
                let (vi, vj) = (View::IDENTITY, View { r, t: tr });
                let (ci, cj) = (vi.centre(), vj.centre());
                let mut score = 0.0;
                let mut good = vec![false; a.len()];
                for k in 0..a.len() {
                    if !front[k] {
                        continue;
                    }
                    let Some(x) = two_view::triangulate_pair(&r, tr, a[k], bb[k]) else {
                        continue;
                    };
                    let angle = triangulate::max_angle_deg(x, &[ci, cj]);
                    if angle >= self.options.min_angle_deg {
                        score += (angle / 4.0).min(1.0);
                        good[k] = true;
                    }
                }
                let slot = if planar {
                    &mut best_deferred
                } else {
                    &mut best
                };
                if slot.as_ref().is_none_or(|b| score > b.score) {
                    *slot = Some(Candidate {
                        score,
                        pair: (i, j),
                        r,
                        t: tr,
                        shared,
                        good,
                    });
                }
            }
        }
        let Some(Candidate {
            pair: (i, j),
            r,
            t: tr,
            shared,
            good,
            ..
        }) = best
            .filter(|b| qualifies(b, min_shared))
            .or(best_deferred.filter(|b| qualifies(b, min_shared)))
        else {
            return Err(SfmError::NoInitialPair(format!(
                "{tried} pairs tried, {deferred} explained by a homography"
            )));
        };
        self.views[i] = Some(View::IDENTITY);
        self.views[j] = Some(View { r, t: tr });
        self.order = vec![i, j];
        for (k, &(track, a, bb)) in shared.iter().enumerate() {
            if good[k] {
                if let Some(x) = two_view::triangulate_pair(&r, tr, a, bb) {
                    self.points[track as usize] = Some(x);
                }
            }
        }
        Ok((i, j))
    }
}

/// Enough of the pair's shared tracks triangulate under a good angle.
fn qualifies(c: &Candidate, min_shared: usize) -> bool {
    c.good.iter().filter(|&&g| g).count() >= min_shared
}
