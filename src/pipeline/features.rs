//! The tracks stage with `--tracker sift`: tracks from SIFT features
//! matched between frame pairs ([`crate::sfm::matches`]) instead of
//! followed frame to frame — for photos taken around a scene, where no
//! tracker bridges two shots. Every pair is matched (or those within
//! `--match-window` in file order), verified by its epipolar geometry,
//! and the verified matches joined into tracks; the rest of `run` takes
//! them as it takes any tracker's.
//!
//! Cached as one file of observations `(track, frame, x, y)`; a re-run
//! with the same frames and settings reuses it.

use std::path::Path;

use rayon::prelude::*;

use super::cache::StageCache;
use super::input::RunInput;
use super::tracks::{working_size, TrackStageOptions, TrackStageOutput};
use super::PipelineError;
use crate::npy;
use crate::sfm::matches::{match_frames, match_pairs, Features, MatchOptions, MatchReport};
use crate::track::sift::{sift, SiftOptions};
use crate::track::{Observation, VisibleTracks};

const OBSERVATIONS: &str = "observations.npy";

fn err(msg: impl std::fmt::Display) -> PipelineError {
    PipelineError {
        stage: "tracks",
        msg: msg.to_string(),
    }
}

/// Runs (or reuses) SIFT matching on every frame of `input` in `dir`.
pub fn sift_stage(
    input: &RunInput,
    options: &TrackStageOptions,
    dir: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<TrackStageOutput, PipelineError> {
    let t = input.len();
    let work = working_size(input.size(), options.max_side);
    let sift_options = SiftOptions::default();
    let match_options = MatchOptions {
        window: options.match_window,
        ..MatchOptions::default()
    };
    let key = serde_json::json!({
        "frames_fnv1a": input.frames_hash, "tracker": "sift", "version": 1,
        "sift": format!("{sift_options:?}"), "matching": format!("{match_options:?}"),
        "working_size": [work.0, work.1],
        // Verification normalises with the camera (a guess is fine, but it
        // is part of what was computed).
        "camera": format!("{:?}", input.camera),
    });
    let mut cache = StageCache::open(&dir.join("sift"), "tracks", &key).map_err(err)?;
    if let Some(visible) = cache
        .reusable(OBSERVATIONS)
        .then(|| cache.read(OBSERVATIONS))
        .flatten()
        .and_then(|b| decode_observations(&b, t))
    {
        log(&format!(
            "tracks: SIFT matches reused ({} tracks)",
            visible.tracks
        ));
        return Ok(TrackStageOutput {
            visible,
            chunks: std::iter::once(0..t).collect(),
            linked: 0,
            reused: true,
        });
    }
    let features = features_of(input, &(0..t).collect::<Vec<_>>(), options)?;
    let mut counts: Vec<usize> = features.iter().map(|f| f.keypoints.len()).collect();
    counts.sort_unstable();
    let (visible, report) = match_frames(&features, &input.camera, &match_options);
    log(&describe(&report, counts[counts.len() / 2], input));
    if visible.tracks == 0 {
        return Err(err(format!(
            "no SIFT feature matched between any two of the {t} frames ({} pairs tried): the \
             frames share no view of the same surfaces, or have no texture",
            report.pairs
        )));
    }
    cache.write(OBSERVATIONS, &encode(&visible)).map_err(err)?;
    Ok(TrackStageOutput {
        visible,
        chunks: std::iter::once(0..t).collect(),
        linked: 0,
        reused: false,
    })
}

/// The log line of a matching.
fn describe(r: &MatchReport, median_features: usize, input: &RunInput) -> String {
    let unmatched = if r.unmatched.is_empty() {
        String::new()
    } else {
        format!(
            "; {} frame(s) in no verified pair: {}",
            r.unmatched.len(),
            r.unmatched
                .iter()
                .map(|&f| input.stems[f].as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    format!(
        "tracks: SIFT, {median_features} features a frame (median); {} of {} pairs verified, {} \
         matches, {} tracks ({} dropped for seeing a frame twice){unmatched}",
        r.verified, r.pairs, r.matches, r.tracks, r.conflicting
    )
}

/// The observations as `[M, 4]` float32 `(track, frame, x, y)` (ids and
/// frames exact below 2²⁴); [`decode_observations`] reads them.
fn encode(v: &VisibleTracks) -> Vec<u8> {
    let data: Vec<f32> = v
        .frames
        .iter()
        .enumerate()
        .flat_map(|(f, obs)| {
            obs.iter()
                .flat_map(move |o| [o.track as f32, f as f32, o.x, o.y])
        })
        .collect();
    npy::encode_f32(&[data.len() / 4, 4], &data)
}

/// The SIFT stage's cached observations (`[M, 4]` float32 `(track, frame,
/// x, y)`, as the stage writes them) for `t` frames; `None` for anything
/// else (the stage then matches again).
pub fn decode_observations(bytes: &[u8], t: usize) -> Option<VisibleTracks> {
    let (shape, data) = npy::decode_f32(bytes).ok()?;
    if shape.len() != 2 || shape[1] != 4 {
        return None;
    }
    let mut frames = vec![Vec::new(); t];
    let mut tracks = 0;
    for o in data.chunks_exact(4) {
        let (track, f) = (o[0] as u32, o[1] as usize);
        frames.get_mut(f)?.push(Observation {
            track,
            x: o[2],
            y: o[3],
        });
        tracks = tracks.max(track as usize + 1);
    }
    // Ids are dense: a track is seen at least twice, so there are at most
    // half as many tracks as observations (a damaged file is recomputed).
    (2 * tracks <= data.len() / 4).then_some(VisibleTracks { frames, tracks })
}

/// SIFT features of `frames` of `input` (at the tracks' working size,
/// positions in the frames' pixels), a frame at a time on every core:
/// frames are read as they are needed, only the features are held.
fn features_of(
    input: &RunInput,
    frames: &[usize],
    options: &TrackStageOptions,
) -> Result<Vec<Features>, PipelineError> {
    let full = input.size();
    let work = working_size(full, options.max_side);
    let (sx, sy) = (full.0 as f32 / work.0 as f32, full.1 as f32 / work.1 as f32);
    let sift_options = SiftOptions::default();
    frames
        .par_iter()
        .map(|&f| {
            let mut image = input.frame(f)?;
            if work != full {
                image = image::imageops::resize(
                    &image,
                    work.0,
                    work.1,
                    image::imageops::FilterType::Triangle,
                );
            }
            let (mut keypoints, descriptors) = sift(&image, &sift_options);
            // In the frames' pixels (centres at integers).
            for k in &mut keypoints {
                k.x = (k.x + 0.5) * sx - 0.5;
                k.y = (k.y + 0.5) * sy - 0.5;
            }
            Ok(Features {
                keypoints,
                descriptors,
            })
        })
        .collect()
}

/// Consecutive frames that share fewer tracks than this are a gap the
/// tracker did not bridge (a cut, a jump, a frame lost from a sampled
/// video): SIM-Sync joins two frames on 12 shared tracks at the least.
pub const GAP_BELOW: usize = 30;

/// One gap and what bridged it.
#[derive(Clone, Debug, PartialEq)]
pub struct Bridge {
    /// The frame before the gap (the gap is between it and the next).
    pub frame: usize,
    /// Tracks the two frames shared.
    pub shared: usize,
    /// SIFT tracks added across the gap (0: it could not be bridged).
    pub tracks: usize,
}

/// Finds where consecutive frames of `visible` share fewer than
/// [`GAP_BELOW`] tracks and matches SIFT across each such gap, between
/// the two frames on either side of it (verified as `--tracker sift`'s
/// matches are); the matches join `visible` as new tracks. What each gap
/// got, in order.
pub fn bridge_gaps(
    input: &RunInput,
    visible: &mut VisibleTracks,
    options: &TrackStageOptions,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<Bridge>, PipelineError> {
    let t = visible.frames.len();
    let shared = |a: &[Observation], b: &[Observation]| {
        let ids: std::collections::HashSet<u32> = a.iter().map(|o| o.track).collect();
        b.iter().filter(|o| ids.contains(&o.track)).count()
    };
    let gaps: Vec<(usize, usize)> = (0..t.saturating_sub(1))
        .map(|f| (f, shared(&visible.frames[f], &visible.frames[f + 1])))
        .filter(|&(_, n)| n < GAP_BELOW)
        .collect();
    let mut bridges = Vec::new();
    // Gaps close together share frames: each frame's features are found
    // once, and dropped when the gaps have moved past it.
    let mut found_features: std::collections::BTreeMap<usize, Features> = Default::default();
    for (f, n) in gaps {
        let frames: Vec<usize> = (f.saturating_sub(3)..=(f + 4).min(t - 1)).collect();
        found_features.retain(|&g, _| g >= frames[0]);
        let missing: Vec<usize> = frames
            .iter()
            .copied()
            .filter(|g| !found_features.contains_key(g))
            .collect();
        for (g, found) in missing.iter().zip(features_of(input, &missing, options)?) {
            found_features.insert(*g, found);
        }
        let features: Vec<Features> = frames.iter().map(|g| found_features[g].clone()).collect();
        let before = frames.iter().filter(|&&g| g <= f).count();
        let pairs: Vec<(usize, usize)> = (0..before)
            .flat_map(|i| (before..frames.len()).map(move |j| (i, j)))
            .collect();
        let (found, _) = match_pairs(&features, &pairs, &input.camera, &MatchOptions::default());
        let first = visible.tracks as u32;
        for (k, obs) in found.frames.into_iter().enumerate() {
            let g = frames[k];
            visible.frames[g].extend(obs.into_iter().map(|o| Observation {
                track: first + o.track,
                ..o
            }));
            visible.frames[g].sort_by_key(|o| o.track);
        }
        visible.tracks += found.tracks;
        log(&format!(
            "tracks: frames {} and {} share {n} tracks: {}",
            input.stems[f],
            input.stems[f + 1],
            if found.tracks == 0 {
                "SIFT found no verified match across the gap either".to_string()
            } else {
                format!("bridged by {} SIFT tracks", found.tracks)
            }
        ));
        bridges.push(Bridge {
            frame: f,
            shared: n,
            tracks: found.tracks,
        });
    }
    Ok(bridges)
}
