//! The fuzz corpora (tools/fuzz/corpus/<target>/, grown by cargo-fuzz on
//! nightly and minimised) and the inputs that once crashed a parser
//! (tools/fuzz/regressions/<target>/) replayed on stable through the same
//! harness the fuzz targets call, so CI checks them: no panic, and errors
//! name their file.

#[path = "../tools/fuzz/harness.rs"]
mod harness;

#[test]
fn every_fuzz_corpus_replays_without_panics() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/fuzz/corpus");
    let mut total = 0;
    for target in harness::TARGETS {
        let dir = root.join(target);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e} (every target has a corpus)", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        inputs.sort();
        assert!(!inputs.is_empty(), "{target}: empty corpus");
        for p in &inputs {
            let data = std::fs::read(p).unwrap();
            let r = std::panic::catch_unwind(|| harness::run(target, &data));
            assert!(r.is_ok(), "{target}: {} panics", p.display());
        }
        total += inputs.len();
    }
    // Inputs that crashed a parser once (tools/fuzz/regressions/<target>/,
    // kept apart so that corpus minimisation cannot drop them).
    let regressions = root.parent().unwrap().join("regressions");
    for target in harness::TARGETS {
        let Ok(entries) = std::fs::read_dir(regressions.join(target)) else {
            continue;
        };
        for p in entries.map(|e| e.unwrap().path()) {
            let data = std::fs::read(&p).unwrap();
            let r = std::panic::catch_unwind(|| harness::run(target, &data));
            assert!(
                r.is_ok(),
                "{target}: regression {} panics again",
                p.display()
            );
            total += 1;
        }
    }
    // Every fuzz binary is a target the harness knows, and the other way round.
    let bins: std::collections::BTreeSet<String> =
        std::fs::read_dir(root.parent().unwrap().join("fuzz_targets"))
            .unwrap()
            .map(|e| {
                e.unwrap()
                    .path()
                    .file_stem()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
    let known: std::collections::BTreeSet<String> =
        harness::TARGETS.iter().map(|t| t.to_string()).collect();
    assert_eq!(bins, known);
    eprintln!(
        "{total} corpus inputs replayed over {} targets",
        harness::TARGETS.len()
    );
}
