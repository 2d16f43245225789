//! Every WGSL file in shaders/ parses and validates with naga (no GPU needed),
//! and the uniform blocks Rust writes have the sizes the WGSL declares.

use std::path::Path;

use splatting_tapir::gpu::pipeline::{reflect_entry, resolve_includes, validate_wgsl};
use splatting_tapir::ops::{uniform_layouts, Activation};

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
    assert!(files.len() >= 3, "found only {files:?}");
    for path in &files {
        let text = std::fs::read_to_string(path).expect("readable shader");
        let source = resolve_includes("test", &text).expect("includes resolve");
        if let Err(e) = validate_wgsl("test", &source) {
            panic!("{}: {e}", path.display());
        }
    }
    eprintln!("validated {} WGSL files", files.len());
}

#[test]
fn uniform_blocks_match_rust_params() {
    for (shader, entry, rust_size) in uniform_layouts() {
        let source = shader.resolved_source().expect("includes resolve");
        let (module, info) = validate_wgsl(shader.name, &source).expect("valid");
        let b = reflect_entry(shader.name, &module, &info, entry).expect("entry exists");
        assert!(
            b.uniform.is_some(),
            "{}::{entry} has no uniform block",
            shader.name
        );
        assert_eq!(
            b.uniform_size as usize, rust_size,
            "{}::{entry}: WGSL uniform block is {} bytes, Rust writes {rust_size}",
            shader.name, b.uniform_size
        );
    }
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
