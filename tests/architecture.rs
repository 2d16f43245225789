//! The house's rules, read off the source: the import graph between the
//! library's top-level modules has no loops, the engine (`gpu`) and the
//! kernel library (`ops`) reach no stage, and no base module reaches the
//! evaluation. Imports are read from every `crate::<module>` path in the
//! files under `src/` (the binary's `main.rs` and `cli/` are not the library).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("dir entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Top-level module -> the top-level modules it names through `crate::`.
fn import_graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for path in files {
        let rel = path.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        if first == "main.rs" || first == "cli" || first == "lib.rs" {
            continue;
        }
        let module = first.trim_end_matches(".rs").to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let deps = graph.entry(module.clone()).or_default();
        let mut rest = text.as_str();
        while let Some(at) = rest.find("crate::") {
            let tail = &rest[at + "crate::".len()..];
            // `$crate::` in macros names the crate root, not a module import.
            let is_macro = rest[..at].ends_with('$');
            let name: String = tail
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !is_macro && !name.is_empty() && name != module && name != "kernel_entry" {
                deps.insert(name);
            }
            rest = tail;
        }
        // `use crate::{a, b}` groups.
        for group in text.split("crate::{").skip(1) {
            let inner = &group[..group.find('}').unwrap_or(0)];
            for part in inner.split(',') {
                let name: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != module {
                    deps.insert(name);
                }
            }
        }
    }
    graph
}

#[test]
fn module_graph_has_no_loops_and_arrows_point_down() {
    let graph = import_graph();
    for (m, deps) in &graph {
        eprintln!("{m} -> {deps:?}");
    }
    for known in [
        "gpu", "ops", "geometry", "track", "depth", "pose", "eval", "fileio",
    ] {
        assert!(graph.contains_key(known), "{known} not found in src/");
    }
    // Loops: repeatedly remove modules that depend on nothing left.
    let mut left = graph.clone();
    while !left.is_empty() {
        let leaves: Vec<String> = left
            .iter()
            .filter(|(_, d)| d.iter().all(|x| !left.contains_key(x)))
            .map(|(m, _)| m.clone())
            .collect();
        assert!(
            !leaves.is_empty(),
            "import loop among {:?}",
            left.keys().collect::<Vec<_>>()
        );
        for m in leaves {
            left.remove(&m);
        }
    }
    let stages = [
        "frames", "track", "depth", "lift", "pose", "splat", "pipeline", "datasets", "export",
        "synth", "eval", "selftest",
    ];
    for engine in ["gpu", "ops"] {
        for d in &graph[engine] {
            assert!(
                !stages.contains(&d.as_str()),
                "{engine} reaches the stage {d}"
            );
        }
    }
    assert!(
        !graph["gpu"].contains("ops"),
        "the engine reaches the kernel library"
    );
    for base in [
        "gpu", "ops", "geometry", "fileio", "npy", "seeded", "datasets", "export",
    ] {
        if let Some(deps) = graph.get(base) {
            assert!(!deps.contains("eval"), "{base} reaches eval");
        }
    }
    assert!(
        !(graph["eval"].contains("datasets") && graph["datasets"].contains("eval")),
        "eval and datasets import each other"
    );
    for d in &graph["geometry"] {
        assert!(
            ["fileio", "seeded", "npy"].contains(&d.as_str()),
            "geometry reaches {d}"
        );
    }
}
