//! What the RANSAC loops share: their settings, seeded samples, and the
//! adaptive number of trials.

use crate::seeded::splitmix64;

/// How a RANSAC runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ransac {
    /// Largest error of an inlier, normalised units (pixels / focal length).
    pub threshold: f64,
    /// Samples at most (fewer once `confidence` is reached).
    pub max_iterations: usize,
    /// Probability of having drawn one all-inlier sample.
    pub confidence: f64,
    /// Seed of the samples.
    pub seed: u64,
}

/// `k` distinct indices below `n`, drawn from the stream `(seed, *draw..)`.
pub fn sample<const K: usize>(n: usize, seed: u64, draw: &mut u64) -> [usize; K] {
    let mut idx = [0usize; K];
    let mut k = 0;
    while k < K {
        let c = (splitmix64(seed, *draw) % n as u64) as usize;
        *draw += 1;
        if !idx[..k].contains(&c) {
            idx[k] = c;
            k += 1;
        }
    }
    idx
}

/// RANSAC's number of samples for `confidence` given the inlier ratio
/// `w` and a sample size `k`, within `[min, max]`.
pub fn ransac_trials(w: f64, k: i32, confidence: f64, min: usize, max: usize) -> usize {
    let good = w.powi(k);
    if good >= 1.0 {
        return min;
    }
    if good <= 0.0 {
        return max;
    }
    let n = ((1.0 - confidence).ln() / (1.0 - good).ln()).ceil();
    (n.max(min as f64) as usize).min(max)
}
