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

/// The modules left when those that depend on nothing left are removed
/// over and over: `None` when that empties the graph (no import loop),
/// else the loops and what hangs on them.
fn circle(
    graph: &BTreeMap<String, BTreeSet<String>>,
) -> Option<BTreeMap<String, BTreeSet<String>>> {
    let mut left = graph.clone();
    while !left.is_empty() {
        let leaves: Vec<String> = left
            .iter()
            .filter(|(_, d)| d.iter().all(|x| !left.contains_key(x)))
            .map(|(m, _)| m.clone())
            .collect();
        if leaves.is_empty() {
            return Some(left);
        }
        for m in leaves {
            left.remove(&m);
        }
    }
    None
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
    if let Some(left) = circle(&graph) {
        panic!("import loop among {:?}", left.keys().collect::<Vec<_>>());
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

/// A file's module path inside its room (`src/<room>/`): `a.rs` is `[a]`,
/// `sub/mod.rs` is `[sub]`, `sub/x.rs` is `[sub, x]`, the room's `mod.rs` `[]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

/// The room's submodules each file of `room` reaches through `super::` and
/// `crate::<room>::` (submodule -> submodules it names).
fn room_graph(room: &str) -> BTreeMap<String, BTreeSet<String>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src").join(room);
    let mut files = Vec::new();
    rust_files(&dir, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    for path in files {
        let module = module_path(path.strip_prefix(&dir).unwrap());
        let Some(own) = module.first().cloned() else {
            continue; // the room's mod.rs
        };
        let text = std::fs::read_to_string(&path).unwrap();
        let deps = graph.entry(own.clone()).or_default();
        let mut add = |resolved: Vec<String>, tail: &str| {
            // `super::{a, b}` names several.
            let names: Vec<String> = match tail.strip_prefix('{') {
                Some(group) => group[..group.find('}').unwrap_or(0)]
                    .split(',')
                    .map(|p| ident(p.trim()))
                    .collect(),
                None => vec![ident(tail)],
            };
            for n in names.into_iter().filter(|n| !n.is_empty()) {
                let mut full = resolved.clone();
                full.push(n);
                if let Some(first) = full.first() {
                    if *first != own && first != "self" {
                        deps.insert(first.clone());
                    }
                }
            }
        };
        let mut rest = text.as_str();
        while let Some(at) = rest.find("super::") {
            // Count the chain: super::super:: climbs once per word.
            let mut level = 1;
            let mut tail = &rest[at + "super::".len()..];
            while let Some(t) = tail.strip_prefix("super::") {
                level += 1;
                tail = t;
            }
            let is_word_start = at == 0
                || !rest[..at]
                    .chars()
                    .last()
                    .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':');
            if is_word_start && level <= module.len() {
                let base = module[..module.len() - level].to_vec();
                add(base, tail);
            }
            rest = tail;
        }
        let prefix = format!("crate::{room}::");
        let mut rest = text.as_str();
        while let Some(at) = rest.find(&prefix) {
            let tail = &rest[at + prefix.len()..];
            add(Vec::new(), tail);
            rest = tail;
        }
    }
    graph
}

/// Issue 26: no import circle inside a room (a stage's files layered, no
/// arrow back up), `cli/` reaches only the library's stage functions (never
/// the trainer, nor a raw dispatch), and kernels are launched through the
/// typed `Kernel::launch`: `GpuContext::dispatch` is not called outside the
/// engine.
#[test]
fn rooms_have_no_circles_and_only_the_engine_dispatches() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let rooms: Vec<String> = std::fs::read_dir(&src)
        .unwrap()
        .flatten()
        // The engine's context, tensors, pipelines and kernels are one
        // unit by design (a context makes tensors and pipelines and
        // launches kernels that bind tensors); the rule is for the stages.
        .filter(|e| e.path().is_dir() && e.file_name() != "cli" && e.file_name() != "gpu")
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(rooms.len() >= 9, "{rooms:?}");
    let mut circles = Vec::new();
    for room in &rooms {
        if let Some(left) = circle(&room_graph(room)) {
            circles.push(format!("src/{room}/ among {left:?}"));
        }
    }
    assert!(
        circles.is_empty(),
        "import circles inside rooms: {circles:#?}"
    );
    // The rule holds for something: the pipeline's stages sit under its run.
    let pipeline = room_graph("pipeline");
    assert!(pipeline["run"].contains("poses") && pipeline["run"].contains("splats"));
    assert!(!pipeline["poses"].contains("run"), "{pipeline:?}");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    for path in files {
        let rel = path.strip_prefix(&src).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        if !rel.starts_with("gpu") {
            assert!(
                !text.contains(".dispatch(") && !text.contains(".dispatch_with_textures("),
                "{}: a raw dispatch; launch the typed Kernel instead",
                rel.display()
            );
        }
        if rel.starts_with("cli") {
            // The stage cache, the trainer and the trackers' own loops are
            // the library's: a command that opens one has copied a stage.
            for word in [
                "Trainer::",
                "Trainer {",
                ".spec()",
                "StageCache",
                "track_with_progress",
                "estimate_into",
                "fit(",
            ] {
                assert!(
                    !text.contains(word),
                    "{}: the command line reaches '{word}' (call the library's stage functions)",
                    rel.display()
                );
            }
        }
    }
}

/// Issue 26: the command line stays thin (under 1,300 lines: argument
/// definitions and calls) and no file of the library grows past 600 lines,
/// the size past which the review found files mixing concerns.
#[test]
fn the_command_line_is_thin_and_files_stay_small() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let lines = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    let cli: usize = files
        .iter()
        .filter(|p| p.strip_prefix(&src).unwrap().starts_with("cli"))
        .map(|p| lines(p))
        .sum();
    assert!(cli < 1300, "src/cli/ has {cli} lines (at most 1,299)");
    assert!(
        cli > 500,
        "src/cli/ has {cli} lines: are the commands there?"
    );
    let large: Vec<String> = files
        .iter()
        .filter(|p| lines(p) > 600)
        .map(|p| format!("{} ({} lines)", p.display(), lines(p)))
        .collect();
    assert!(large.is_empty(), "files over 600 lines: {large:#?}");
}
