//! The stage cache: reuse only what a run with the same inputs finished and
//! what is still intact on disk.

use splatting_tapir::pipeline::StageCache;

#[test]
fn outputs_are_reused_only_when_inputs_match_and_files_are_intact() {
    let dir = tempfile::tempdir().unwrap();
    let inputs = serde_json::json!({"weights": "a.safetensors", "size": 518});
    let mut cache = StageCache::open(dir.path(), "depth", &inputs).unwrap();
    assert!(!cache.reusable("f.npy"));
    cache.write("f.npy", b"first map").unwrap();
    cache.write("g.npy", b"second map").unwrap();
    assert_eq!(cache.read("f.npy").as_deref(), Some(&b"first map"[..]));

    // Same inputs (keys in another order: the JSON is canonical): reused.
    let again = serde_json::json!({"size": 518, "weights": "a.safetensors"});
    let cache = StageCache::open(dir.path(), "depth", &again).unwrap();
    assert!(cache.reusable("f.npy") && cache.reusable("g.npy"));

    // A truncated or altered file is not reused, the others still are.
    std::fs::write(dir.path().join("f.npy"), b"first").unwrap();
    std::fs::write(dir.path().join("g.npy"), b"second mop").unwrap();
    let cache = StageCache::open(dir.path(), "depth", &again).unwrap();
    assert!(!cache.reusable("f.npy") && !cache.reusable("g.npy"));

    // A changed option drops every record, even of intact files.
    let mut cache = StageCache::open(dir.path(), "depth", &again).unwrap();
    cache.write("f.npy", b"first map").unwrap();
    let other = serde_json::json!({"size": 336, "weights": "a.safetensors"});
    let cache = StageCache::open(dir.path(), "depth", &other).unwrap();
    assert!(!cache.reusable("f.npy"));
    // ... and going back does not resurrect them.
    let cache = StageCache::open(dir.path(), "depth", &again).unwrap();
    assert!(!cache.reusable("f.npy"));
}

#[test]
fn a_torn_journal_line_is_not_a_record() {
    let dir = tempfile::tempdir().unwrap();
    let inputs = serde_json::json!({"x": 1});
    let mut cache = StageCache::open(dir.path(), "track", &inputs).unwrap();
    cache.write("a.npy", b"aaaa").unwrap();
    cache.write("b.npy", b"bbbb").unwrap();
    // A process killed while appending leaves half a line.
    let journal = dir.path().join("track.cache");
    let text = std::fs::read_to_string(&journal).unwrap();
    std::fs::write(&journal, &text[..text.len() - 3]).unwrap();
    let cache = StageCache::open(dir.path(), "track", &inputs).unwrap();
    assert!(cache.reusable("a.npy"));
    assert!(!cache.reusable("b.npy"));
    // Invalidation (--overwrite) forgets everything.
    let mut cache = cache;
    cache.invalidate(&inputs).unwrap();
    assert!(!cache.reusable("a.npy"));
}
