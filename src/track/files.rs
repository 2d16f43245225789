//! The tracker's outputs as `.npy` files, the layout `splatting-tapir
//! track` writes and the pipeline caches: `tracks.npy` N×T×2 (x, y),
//! `occlusion.npy` and `expected_dist.npy` N×T logits, `visible.npy` N×T
//! booleans (tapnet's rule), `queries.npy` N×3 (t, y, x).

use super::clip::Query;
use super::clip::Tracks;
use super::config::TrackError;
use super::points::encode_queries;
use crate::npy;

/// The files, in the order [`encode`] returns them.
pub const OUTPUTS: [&str; 5] = [
    "tracks.npy",
    "occlusion.npy",
    "expected_dist.npy",
    "visible.npy",
    "queries.npy",
];

/// The files a tracker writes: all five, or for a tracker without logits
/// (KLT) tracks, visibility and queries.
pub fn outputs(without_logits: bool) -> Vec<&'static str> {
    if without_logits {
        vec![OUTPUTS[0], OUTPUTS[3], OUTPUTS[4]]
    } else {
        OUTPUTS.to_vec()
    }
}

/// Tracks from `tracks.npy` and a boolean `visible.npy` (a tracker without
/// logits): visibility becomes ±20 logits, as [`crate::track::klt`] writes them.
pub fn decode_klt(
    tracks: &[u8],
    visible: &[u8],
    points: usize,
    frames: usize,
) -> Result<Tracks, TrackError> {
    let (s, pos) =
        npy::decode_f32(tracks).map_err(|e| TrackError::Input(format!("{}: {e}", OUTPUTS[0])))?;
    if s != [points, frames, 2] {
        return Err(TrackError::Input(format!(
            "{}: shape {s:?}, expected {:?}",
            OUTPUTS[0],
            [points, frames, 2]
        )));
    }
    let (s, vis) =
        npy::decode_bool(visible).map_err(|e| TrackError::Input(format!("{}: {e}", OUTPUTS[3])))?;
    if s != [points, frames] {
        return Err(TrackError::Input(format!(
            "{}: shape {s:?}, expected {:?}",
            OUTPUTS[3],
            [points, frames]
        )));
    }
    let logit: Vec<f32> = vis.iter().map(|&v| if v { -20.0 } else { 20.0 }).collect();
    Ok(Tracks {
        points,
        frames,
        tracks: pos,
        occlusion: logit.clone(),
        expected_dist: logit,
    })
}

/// Every output file of `tracks` for `queries`, as (name, bytes).
pub fn encode(tracks: &Tracks, queries: &[Query]) -> Vec<(&'static str, Vec<u8>)> {
    let (n, t) = (tracks.points, tracks.frames);
    vec![
        (OUTPUTS[0], npy::encode_f32(&[n, t, 2], &tracks.tracks)),
        (OUTPUTS[1], npy::encode_f32(&[n, t], &tracks.occlusion)),
        (OUTPUTS[2], npy::encode_f32(&[n, t], &tracks.expected_dist)),
        (OUTPUTS[3], npy::encode_bool(&[n, t], &tracks.visible())),
        (OUTPUTS[4], encode_queries(queries)),
    ]
}

/// Tracks of `points` queries over `frames` frames from the bytes of
/// `tracks.npy`, `occlusion.npy` and `expected_dist.npy`.
pub fn decode(
    [tracks, occlusion, expected_dist]: [&[u8]; 3],
    points: usize,
    frames: usize,
) -> Result<Tracks, TrackError> {
    let read = |name: &str, bytes: &[u8], shape: &[usize]| -> Result<Vec<f32>, TrackError> {
        let (s, data) =
            npy::decode_f32(bytes).map_err(|e| TrackError::Input(format!("{name}: {e}")))?;
        if s != shape {
            return Err(TrackError::Input(format!(
                "{name}: shape {s:?}, expected {shape:?}"
            )));
        }
        Ok(data)
    };
    Ok(Tracks {
        points,
        frames,
        tracks: read(OUTPUTS[0], tracks, &[points, frames, 2])?,
        occlusion: read(OUTPUTS[1], occlusion, &[points, frames])?,
        expected_dist: read(OUTPUTS[2], expected_dist, &[points, frames])?,
    })
}
