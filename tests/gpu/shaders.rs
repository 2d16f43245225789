//! Every WGSL file in shaders/ parses and validates with naga (no GPU needed),
//! and the uniform blocks Rust writes have the sizes the WGSL declares.

use std::path::Path;

use splatting_tapir::gpu::kernel::registered_entries;
use splatting_tapir::gpu::pipeline::{
    expand_unrolls, reflect_entry, resolve_includes, validate_wgsl, SHADER_FILES,
};
use splatting_tapir::ops::Activation;

fn wgsl_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("shaders/ is readable") {
        let path = entry.expect("dir entry").path();
        if path.is_dir() {
            wgsl_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "wgsl") {
            out.push(path);
        }
    }
}

#[test]
fn every_shader_file_validates() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files = Vec::new();
    wgsl_files(&root, &mut files);
    // The embedded table (what `//#include` resolves against) is every file on disk.
    let mut on_disk: Vec<String> = files
        .iter()
        .map(|p| {
            p.strip_prefix(&root)
                .unwrap()
                .to_string_lossy()
                .replace('\\', "/")
        })
        .collect();
    on_disk.sort();
    let mut embedded: Vec<String> = SHADER_FILES.iter().map(|(p, _)| p.to_string()).collect();
    embedded.sort();
    assert_eq!(embedded, on_disk, "shader table vs shaders/");
    // `*.part.wgsl` files are fragments, valid only inside the files that
    // include them (a kernel body shared by variants); every other file
    // validates on its own, and every fragment is included by one of them.
    let mut validated = 0;
    let mut fragments = Vec::new();
    let mut included = String::new();
    for path in &files {
        let text = std::fs::read_to_string(path).expect("readable shader");
        if path.to_string_lossy().ends_with(".part.wgsl") {
            fragments.push(
                path.strip_prefix(&root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/"),
            );
            continue;
        }
        included.push_str(&text);
        let source = resolve_includes("test", &text).expect("includes resolve");
        if let Err(e) = validate_wgsl("test", &source) {
            panic!("{}: {e}", path.display());
        }
        validated += 1;
    }
    for f in &fragments {
        assert!(
            included.contains(&format!("//#include \"{f}\"")),
            "fragment {f} is included by no shader"
        );
    }
    assert_eq!(validated + fragments.len(), on_disk.len());
    eprintln!("validated {validated} WGSL files");
}

#[test]
fn uniform_blocks_match_rust_params() {
    let entries: Vec<_> = registered_entries().collect();
    // Every family registers its entries (a declaration outside the registry
    // cannot be launched, see gpu::kernel).
    for family in ["gpu/", "ops/", "track/"] {
        assert!(
            entries.iter().any(|e| e.shader.name.starts_with(family)),
            "no registered entry under shaders/{family}"
        );
    }
    let mut seen = std::collections::HashSet::new();
    for e in &entries {
        assert!(
            seen.insert((e.shader.name, e.entry)),
            "{}::{} declared twice",
            e.shader.name,
            e.entry
        );
        let source = e.shader.resolved_source().expect("includes resolve");
        let (module, info) = validate_wgsl(e.shader.name, &source).expect("valid");
        let b = reflect_entry(e.shader.name, &module, &info, e.entry).expect("entry exists");
        assert_eq!(
            b.uniform_size as usize, e.params_size,
            "{}::{}: WGSL uniform block is {} bytes, Rust writes {} ({} bytes)",
            e.shader.name, e.entry, b.uniform_size, e.params, e.params_size
        );
        assert_eq!(
            b.uniform.is_some(),
            e.params_size > 0,
            "{}::{}",
            e.shader.name,
            e.entry
        );
    }
    eprintln!("{} registered kernel entries", entries.len());
}

#[test]
fn activation_codes_match_wgsl() {
    let source = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/common/activation.wgsl"),
    )
    .expect("readable");
    let module = naga::front::wgsl::parse_str(&source).expect("parses");
    for act in Activation::ALL {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(act.wgsl_name()))
            .unwrap_or_else(|| panic!("{} not in activation.wgsl", act.wgsl_name()));
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => {
                assert_eq!(v, act as u32, "{}", act.wgsl_name())
            }
            ref e => panic!("{}: unexpected initialiser {e:?}", act.wgsl_name()),
        }
    }
}

#[test]
fn unroll_blocks_expand_with_index_expressions() {
    let src = "a\n//#unroll R 3\n    x{R} = y{R/2} + z{R%2} * {R*4} + {R+1};\n//#end\nb\n";
    let out = expand_unrolls("test", src).expect("expands");
    assert_eq!(
        out,
        "a\n    x0 = y0 + z0 * 0 + 1;\n    x1 = y0 + z1 * 4 + 2;\n    x2 = y1 + z0 * 8 + 3;\nb\n"
    );
    // Braces that do not name the unroll variable are WGSL, left alone.
    let out = expand_unrolls("test", "//#unroll G 2\nif a {G} {b}\n//#end\n").expect("expands");
    assert_eq!(out, "if a 0 {b}\nif a 1 {b}\n");
    for (bad, why) in [
        ("//#unroll R\n//#end\n", "expected '//#unroll NAME COUNT'"),
        ("//#unroll R x\n//#end\n", "not an integer"),
        ("//#unroll R 2\nx{R}\n", "has no '//#end'"),
        ("//#end\n", "without"),
        ("//#unroll R 2\n//#unroll S 2\n//#end\n//#end\n", "nested"),
        ("//#unroll R 2\nx{R/0}\n//#end\n", "bad unroll expression"),
        ("//#unroll R 2\nx{R\n//#end\n", "unclosed"),
    ] {
        let e = expand_unrolls("test", bad).expect_err(bad).to_string();
        assert!(e.contains(why), "{bad:?}: {e}");
    }
}
