//! The safetensors loader: dtype conversion, scoped names, and errors that
//! name the tensor and both shapes.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, TensorView};
use splatting_tapir::gpu::{WeightError, Weights};

use crate::common::ctx;

fn write_file(dir: &std::path::Path) -> std::path::PathBuf {
    let f32s: Vec<u8> = [1.5f32, -2.0, 3.25, 0.0, 7.0, -0.5]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let f16s: Vec<u8> = [0.5f32, -1.0, 65504.0, 1e-3]
        .iter()
        .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
        .collect();
    let bf16s: Vec<u8> = [3.0f32, -0.125]
        .iter()
        .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
        .collect();
    let ints: Vec<u8> = [1i64, 2].iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut tensors = HashMap::new();
    tensors.insert(
        "encoder.layer.0.weight",
        TensorView::new(Dtype::F32, vec![2, 3], &f32s).unwrap(),
    );
    tensors.insert(
        "encoder.layer.0.bias",
        TensorView::new(Dtype::F16, vec![4], &f16s).unwrap(),
    );
    tensors.insert(
        "head.scale",
        TensorView::new(Dtype::BF16, vec![2], &bf16s).unwrap(),
    );
    tensors.insert(
        "head.steps",
        TensorView::new(Dtype::I64, vec![2], &ints).unwrap(),
    );
    let path = dir.join("model.safetensors");
    safetensors::serialize_to_file(tensors, None, &path).unwrap();
    path
}

#[test]
fn converts_dtypes_and_uploads() {
    let dir = tempfile::tempdir().unwrap();
    let w = Weights::open(write_file(dir.path())).unwrap();
    assert_eq!(w.names().len(), 4);
    let layer = w.scope("encoder").pp("layer").pp(0);
    assert_eq!(
        layer.host("weight", &[2, 3]).unwrap(),
        vec![1.5, -2.0, 3.25, 0.0, 7.0, -0.5]
    );
    let bias = layer.host("bias", &[4]).unwrap();
    assert_eq!(&bias[..3], &[0.5, -1.0, 65504.0]);
    assert!((bias[3] - 1e-3).abs() < 1e-6);
    assert_eq!(w.host("head.scale", &[2]).unwrap(), vec![3.0, -0.125]);
    let t = layer.tensor(ctx(), "weight", &[2, 3]).unwrap();
    assert_eq!(t.shape(), &[2, 3]);
    assert_eq!(t.to_vec(ctx()).unwrap()[2], 3.25);
}

#[test]
fn missing_tensor_names_it_and_suggests() {
    let dir = tempfile::tempdir().unwrap();
    let w = Weights::open(write_file(dir.path())).unwrap();
    let e = w.host("encoder.layers.0.weight", &[2, 3]).unwrap_err();
    assert!(matches!(e, WeightError::Missing { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("'encoder.layers.0.weight'") && msg.contains("[2, 3]"),
        "{msg}"
    );
    assert!(
        msg.contains("encoder.layer.0.weight"),
        "no suggestion: {msg}"
    );
}

#[test]
fn wrong_shape_gives_both_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let w = Weights::open(write_file(dir.path())).unwrap();
    let e = w.host("encoder.layer.0.weight", &[3, 2]).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, WeightError::Shape { .. }), "{msg}");
    assert!(
        msg.contains("[2, 3]") && msg.contains("[3, 2]") && msg.contains("encoder.layer.0.weight"),
        "{msg}"
    );
    let e = w.host("head.steps", &[2]).unwrap_err();
    assert!(e.to_string().contains("I64"), "{e}");
}

#[test]
fn truncated_and_corrupt_files_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 5]).unwrap();
    let e = Weights::open(&cut)
        .err()
        .expect("truncated file must not open");
    let msg = e.to_string();
    assert!(matches!(e, WeightError::Truncated { .. }), "{msg}");
    assert!(
        msg.contains("truncated") && msg.contains("cut.safetensors") && msg.contains('\''),
        "{msg}"
    );
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"this is not a safetensors file at all").unwrap();
    let e = Weights::open(&junk).err().expect("junk must not open");
    assert!(matches!(e, WeightError::Corrupt { .. }), "{e}");
    let e = Weights::open(dir.path().join("absent.safetensors"))
        .err()
        .unwrap();
    assert!(matches!(e, WeightError::Io { .. }) && e.to_string().contains("absent.safetensors"));
}

/// Issue 17, defect 5: a checkpoint holding NaN is refused, naming the
/// tensor (it used to give a constant depth map and exit 0).
#[test]
fn non_finite_values_are_refused_naming_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let good: Vec<u8> = [1.0f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let bad: Vec<u8> = [0.5f32, f32::NAN, f32::INFINITY, 1.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let nan16: Vec<u8> = [half::f16::NAN, half::f16::ONE]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let mut tensors = HashMap::new();
    tensors.insert(
        "a.weight",
        TensorView::new(Dtype::F32, vec![2], &good).unwrap(),
    );
    tensors.insert(
        "b.weight",
        TensorView::new(Dtype::F32, vec![4], &bad).unwrap(),
    );
    tensors.insert(
        "c.bias",
        TensorView::new(Dtype::F16, vec![2], &nan16).unwrap(),
    );
    let path = dir.path().join("nan.safetensors");
    std::fs::write(&path, safetensors::serialize(&tensors, None).unwrap()).unwrap();
    let w = Weights::open(&path).unwrap();
    assert_eq!(w.host("a.weight", &[2]).unwrap(), vec![1.0, 2.0]);
    let e = w.host("b.weight", &[4]).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            WeightError::NonFinite {
                count: 2,
                first: 1,
                ..
            }
        ) && msg.contains("'b.weight'")
            && msg.contains("nan.safetensors")
            && msg.contains("weights/README.md"),
        "{msg}"
    );
    assert!(matches!(
        w.tensor(ctx(), "c.bias", &[2]).unwrap_err(),
        WeightError::NonFinite {
            count: 1,
            first: 0,
            ..
        }
    ));
}
