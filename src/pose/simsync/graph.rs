//! The view graph: which frame pairs are connected, and by which lifted correspondences.
//!
//! Edge rule: frames `i < j` are joined when they share at least
//! [`GraphConfig::min_shared_tracks`] track ids, optionally only when `j - i` is at most
//! [`GraphConfig::temporal_window`]. With [`GraphConfig::max_neighbours`] = `M`, each frame
//! ranks its candidate partners by shared-track count (ties: nearer frame first, then lower
//! index) and nominates its top `M`, and with [`GraphConfig::far_partners`] = `L` also its top
//! `L` among the partners more than `M` frames away, and always the next frame (when they
//! share enough); an edge is kept when either endpoint nominates it.

use glam::DVec3;

use super::SimSyncError;

/// Lifted observations of one frame: 3D points in that frame's coordinates with their track ids.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameObservations {
    /// Lifted points (`depth * K^-1 [u; 1]`) in the frame's camera coordinates.
    pub points: Vec<DVec3>,
    /// Track id of each point; a track id appears at most once per frame.
    pub tracks: Vec<u32>,
    /// Optional non-negative confidence of each point (1 when absent).
    pub weights: Option<Vec<f64>>,
}

impl FrameObservations {
    fn weight(&self, index: usize) -> f64 {
        self.weights.as_ref().map_or(1.0, |w| w[index])
    }
}

/// How the view graph is chosen (see the module documentation for the rule).
#[derive(Debug, Clone, PartialEq)]
pub struct GraphConfig {
    /// Minimum number of shared tracks for a frame pair to become an edge (at least 1).
    pub min_shared_tracks: usize,
    /// When set, only pairs with `j - i <= window` are considered.
    pub temporal_window: Option<usize>,
    /// When set, each frame nominates at most this many partners.
    pub max_neighbours: Option<usize>,
    /// With [`GraphConfig::max_neighbours`] = `M`, each frame also nominates this many
    /// partners more than `M` frames away (the most shared tracks first): a loop's edges, whose
    /// frames share only the tracks guided matching linked (`sfm::link`), never
    /// rank among a frame's neighbours in time, which share hundreds.
    pub far_partners: usize,
    /// Weight each correspondence by the inverse of its expected variance
    /// under track noise: a pixel error δ at depth z moves a lifted point
    /// by z·δ/f across the ray, so the difference of the two lifted points
    /// varies as z_p² + z_q². (A depth error proportional to depth, as a
    /// learned model's, varies the same way.) The weights are then scaled so
    /// that this factor's median is 1: the solution does not depend on a
    /// common factor, and the costs keep their size.
    pub depth_weighted: bool,
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            min_shared_tracks: 6,
            temporal_window: None,
            max_neighbours: None,
            far_partners: 0,
            depth_weighted: false,
        }
    }
}

/// One correspondence of an edge `(i, j)`: the same track seen as `p` in frame `i` and `q` in frame `j`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Track id.
    pub track: u32,
    /// Point in frame `i`.
    pub p: DVec3,
    /// Point in frame `j`.
    pub q: DVec3,
    /// Product of the two observation weights (with
    /// [`GraphConfig::depth_weighted`], over the depth variance factor).
    pub weight: f64,
}

/// An edge of the view graph between local frames `i < j`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// First frame (local index).
    pub i: usize,
    /// Second frame (local index), `j > i`.
    pub j: usize,
    /// The shared tracks of the pair.
    pub correspondences: Vec<Correspondence>,
}

/// Frame, edge and correspondence counts of a view graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphSummary {
    /// Number of frames.
    pub frames: usize,
    /// Number of edges.
    pub edges: usize,
    /// Number of correspondences over all edges.
    pub correspondences: usize,
}

/// A view graph over a set of frames; local frame `k` is input frame `frames[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewGraph {
    /// Input frame index of each local frame.
    pub frames: Vec<usize>,
    /// Edges, sorted by `(i, j)`.
    pub edges: Vec<Edge>,
}

fn validate(obs: &[FrameObservations]) -> Result<(), SimSyncError> {
    for (frame, o) in obs.iter().enumerate() {
        if o.points.len() != o.tracks.len() {
            return Err(SimSyncError::LengthMismatch {
                frame,
                points: o.points.len(),
                values: o.tracks.len(),
            });
        }
        if let Some(w) = &o.weights {
            if w.len() != o.points.len() {
                return Err(SimSyncError::LengthMismatch {
                    frame,
                    points: o.points.len(),
                    values: w.len(),
                });
            }
        }
        for (index, p) in o.points.iter().enumerate() {
            let w = o.weight(index);
            if !p.is_finite() || !w.is_finite() || w < 0.0 {
                return Err(SimSyncError::InvalidObservation { frame, index });
            }
        }
    }
    Ok(())
}

/// Calls `f(frame_a, index_a, frame_b, index_b)` for every pair of observations of the same track
/// with `frame_a < frame_b`. `entries` is sorted by `(track, frame)`.
fn for_each_pair(entries: &[(u32, u32, u32)], mut f: impl FnMut(u32, usize, usize, usize, usize)) {
    let mut start = 0;
    while start < entries.len() {
        let track = entries[start].0;
        let mut end = start + 1;
        while end < entries.len() && entries[end].0 == track {
            end += 1;
        }
        for a in start..end {
            for b in a + 1..end {
                let (_, fa, ia) = entries[a];
                let (_, fb, ib) = entries[b];
                f(track, fa as usize, ia as usize, fb as usize, ib as usize);
            }
        }
        start = end;
    }
}

/// [`GraphConfig::depth_weighted`]: divides every correspondence's weight by
/// z_p² + z_q², times the median of that over the graph.
fn depth_weigh(edges: &mut [Edge]) {
    let variance = |c: &Correspondence| c.p.z * c.p.z + c.q.z * c.q.z;
    let mut all: Vec<f64> = edges
        .iter()
        .flat_map(|e| e.correspondences.iter().map(variance))
        .filter(|v| *v > 0.0)
        .collect();
    if all.is_empty() {
        return;
    }
    let mid = all.len() / 2;
    let median = *all.select_nth_unstable_by(mid, f64::total_cmp).1;
    for c in edges.iter_mut().flat_map(|e| e.correspondences.iter_mut()) {
        let v = variance(c);
        if v > 0.0 {
            c.weight *= median / v;
        }
    }
}

impl ViewGraph {
    /// Builds the view graph of all input frames by the rule of [`GraphConfig`].
    ///
    /// Cost: sorting the observations plus one pass over the correspondences (pairs of
    /// observations of the same track), with an `N x N` table of pair counts.
    pub fn build(obs: &[FrameObservations], config: &GraphConfig) -> Result<Self, SimSyncError> {
        if obs.is_empty() {
            return Err(SimSyncError::Empty);
        }
        if config.min_shared_tracks == 0 {
            return Err(SimSyncError::InvalidConfig(
                "min_shared_tracks must be at least 1".into(),
            ));
        }
        validate(obs)?;
        let n = obs.len();
        let mut entries: Vec<(u32, u32, u32)> =
            Vec::with_capacity(obs.iter().map(|o| o.tracks.len()).sum());
        for (frame, o) in obs.iter().enumerate() {
            for (index, &track) in o.tracks.iter().enumerate() {
                entries.push((track, frame as u32, index as u32));
            }
        }
        entries.sort_unstable();
        if let Some(w) = entries
            .windows(2)
            .find(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1)
        {
            return Err(SimSyncError::DuplicateTrack {
                frame: w[0].1 as usize,
                track: w[0].0,
            });
        }
        let in_window = |a: usize, b: usize| config.temporal_window.is_none_or(|w| b - a <= w);
        let mut shared = vec![0u32; n * n];
        for_each_pair(&entries, |_, fa, _, fb, _| {
            if in_window(fa, fb) {
                shared[fa * n + fb] += 1;
            }
        });
        let k = config.min_shared_tracks as u32;
        let mut keep = vec![false; n * n];
        match config.max_neighbours {
            None => {
                for (kept, &count) in keep.iter_mut().zip(&shared) {
                    *kept = count >= k;
                }
            }
            Some(m) => {
                for f in 0..n {
                    let pair = |g: usize| if f < g { f * n + g } else { g * n + f };
                    let mut partners: Vec<usize> =
                        (0..n).filter(|&g| g != f && shared[pair(g)] >= k).collect();
                    partners
                        .sort_by_key(|&g| (std::cmp::Reverse(shared[pair(g)]), f.abs_diff(g), g));
                    for &g in partners.iter().take(m) {
                        keep[pair(g)] = true;
                    }
                    let far = partners.iter().filter(|&&g| f.abs_diff(g) > m);
                    for &g in far.take(config.far_partners) {
                        keep[pair(g)] = true;
                    }
                    // The next frame too: after a jump, where consecutive
                    // frames share far fewer tracks than each shares with
                    // its own side, neither would nominate the other and
                    // the graph would fall apart there.
                    if f + 1 < n && shared[pair(f + 1)] >= k {
                        keep[pair(f + 1)] = true;
                    }
                }
            }
        }
        let mut edge_of = vec![usize::MAX; n * n];
        let mut edges = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if keep[i * n + j] {
                    edge_of[i * n + j] = edges.len();
                    edges.push(Edge {
                        i,
                        j,
                        correspondences: Vec::with_capacity(shared[i * n + j] as usize),
                    });
                }
            }
        }
        for_each_pair(&entries, |track, fa, ia, fb, ib| {
            let e = edge_of[fa * n + fb];
            if e != usize::MAX {
                edges[e].correspondences.push(Correspondence {
                    track,
                    p: obs[fa].points[ia],
                    q: obs[fb].points[ib],
                    weight: obs[fa].weight(ia) * obs[fb].weight(ib),
                });
            }
        });
        if config.depth_weighted {
            depth_weigh(&mut edges);
        }
        Ok(Self {
            frames: (0..n).collect(),
            edges,
        })
    }

    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.frames.len()
    }

    /// Frame, edge and correspondence counts.
    pub fn summary(&self) -> GraphSummary {
        GraphSummary {
            frames: self.frames.len(),
            edges: self.edges.len(),
            correspondences: self.edges.iter().map(|e| e.correspondences.len()).sum(),
        }
    }

    /// Connected components as sorted lists of local frame indices, ordered by their first frame.
    /// Edges whose correspondences all have zero weight do not connect.
    pub fn components(&self) -> Vec<Vec<usize>> {
        self.components_with(None)
    }

    /// As [`ViewGraph::components`], with each correspondence weight multiplied by
    /// `multipliers[edge][k]` (e.g. GNC inlier weights).
    pub fn components_with(&self, multipliers: Option<&[Vec<f64>]>) -> Vec<Vec<usize>> {
        let n = self.frames.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for (k, e) in self.edges.iter().enumerate() {
            let weight =
                |(m, c): (usize, &Correspondence)| c.weight * multipliers.map_or(1.0, |w| w[k][m]);
            if e.correspondences
                .iter()
                .enumerate()
                .any(|mc| weight(mc) > 0.0)
            {
                let (a, b) = (root(&mut parent, e.i), root(&mut parent, e.j));
                parent[a.max(b)] = a.min(b);
            }
        }
        let mut index_of_root = vec![usize::MAX; n];
        let mut components: Vec<Vec<usize>> = Vec::new();
        for f in 0..n {
            let r = root(&mut parent, f);
            if index_of_root[r] == usize::MAX {
                index_of_root[r] = components.len();
                components.push(Vec::new());
            }
            components[index_of_root[r]].push(f);
        }
        components
    }

    /// [`SimSyncError::Disconnected`] naming the components (input frame indices) unless the
    /// graph, with correspondence weights multiplied by `multipliers`, is connected.
    pub fn ensure_connected(&self, multipliers: Option<&[Vec<f64>]>) -> Result<(), SimSyncError> {
        let components = self.components_with(multipliers);
        if components.len() > 1 {
            return Err(SimSyncError::Disconnected {
                components: components
                    .iter()
                    .map(|c| c.iter().map(|&f| self.frames[f]).collect())
                    .collect(),
            });
        }
        Ok(())
    }

    /// The subgraph induced by the sorted local frames `members`, re-indexed from 0.
    pub fn subgraph(&self, members: &[usize]) -> ViewGraph {
        let mut local = vec![usize::MAX; self.frames.len()];
        for (k, &f) in members.iter().enumerate() {
            local[f] = k;
        }
        let edges = self
            .edges
            .iter()
            .filter(|e| local[e.i] != usize::MAX && local[e.j] != usize::MAX)
            .map(|e| Edge {
                i: local[e.i],
                j: local[e.j],
                correspondences: e.correspondences.clone(),
            })
            .collect();
        ViewGraph {
            frames: members.iter().map(|&f| self.frames[f]).collect(),
            edges,
        }
    }
}
