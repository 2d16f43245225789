//! How a folder's frames are ordered and named: natural order of the file
//! names, and output stems that never collide.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

/// The output stem of each of a folder's `files`: the file stem
/// (`frame_2` for `frame_2.png`), except where two files would share it
/// (`f.png` and `f.jpg`, or `F.png` and `f.png` on a case-insensitive
/// disk): those keep their whole file name (`f.png`, `f.jpg`), so no
/// frame's outputs overwrite another's.
pub fn output_stems(files: &[PathBuf]) -> Vec<String> {
    let name = |p: &Path| {
        p.file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned()
    };
    let mut stems: Vec<String> = files
        .iter()
        .map(|p| {
            p.file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    // Whole names are unique in a folder; each round moves at least one file
    // to its whole name, so this ends.
    loop {
        let mut seen = std::collections::HashMap::<String, usize>::new();
        for s in &stems {
            *seen.entry(s.to_lowercase()).or_default() += 1;
        }
        let mut changed = false;
        for (stem, path) in stems.iter_mut().zip(files) {
            if seen[&stem.to_lowercase()] > 1 && *stem != name(path) {
                *stem = name(path);
                changed = true;
            }
        }
        if !changed {
            return stems;
        }
    }
}

/// Natural order: digit runs compare as numbers (`frame_2` < `frame_10`),
/// the rest case-insensitively; ties fall back to plain byte order.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn chunks(s: &str) -> Vec<(bool, String)> {
        let mut out: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            let digit = c.is_ascii_digit();
            match out.last_mut() {
                Some((d, text)) if *d == digit => text.push(c),
                _ => out.push((digit, c.to_string())),
            }
        }
        out
    }
    let (ca, cb) = (chunks(a), chunks(b));
    for ((da, ta), (db, tb)) in ca.iter().zip(&cb) {
        let ord = match (da, db) {
            (true, true) => {
                let (na, nb) = (ta.trim_start_matches('0'), tb.trim_start_matches('0'));
                na.len().cmp(&nb.len()).then_with(|| na.cmp(nb))
            }
            _ => ta.to_lowercase().cmp(&tb.to_lowercase()),
        };
        if ord != Ordering::Equal {
            return ord;
        }
    }
    ca.len().cmp(&cb.len()).then_with(|| a.cmp(b))
}
