//! Checkpoint tensor lists and variant detection.

use super::*;

#[test]
fn tensor_lists_are_tapnets() {
    for (variant, fixture, params) in [
        (TapirVariant::Tapir, "tapir_256x256", 31_072_327),
        (TapirVariant::BootsTapir, "bootstapir_256x256", 54_699_335),
    ] {
        let c = TapirConfig::new(variant, Temporal::Offline);
        let mut ours = c.tensors();
        let total: usize = ours.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
        ours.sort();
        assert_eq!(ours, reference_list(fixture), "{variant:?}");
        assert_eq!(total, params, "{variant:?} parameters");
    }
}

#[test]
fn variant_is_detected_and_mismatches_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, list: &[(String, Vec<usize>)]| {
        let path = dir.path().join(name);
        synthetic::write_checkpoint(&path, list, SEED).unwrap();
        Weights::open(&path).unwrap()
    };
    let tapir = TapirConfig::new(TapirVariant::Tapir, Temporal::Offline).tensors();
    let w = write("tapir.safetensors", &tapir);
    let c = TapirConfig::detect(&w, None, Temporal::Offline).unwrap();
    assert_eq!((c.variant, c.mixer_input()), (TapirVariant::Tapir, 486));
    let e = TapirConfig::detect(&w, Some(TapirVariant::BootsTapir), Temporal::Offline).unwrap_err();
    assert!(e.to_string().contains("BootsTapir was asked for"), "{e}");

    // BootsTAPIR's mixer without its extra convs is no known variant.
    let boots = TapirConfig::new(TapirVariant::BootsTapir, Temporal::Causal).tensors();
    let no_extra: Vec<_> = boots
        .iter()
        .filter(|(n, _)| !n.starts_with("extra_convs"))
        .cloned()
        .collect();
    let e = TapirConfig::detect(
        &write("mixed.safetensors", &no_extra),
        None,
        Temporal::Causal,
    )
    .unwrap_err();
    assert!(
        matches!(e, TrackError::Variant { .. }) && e.to_string().contains("535"),
        "{e}"
    );

    // A renamed and a reshaped tensor are named with both shapes.
    let target = "torch_pips_mixer.blocks.7.mlp1_up.weight";
    let renamed: Vec<_> = tapir
        .iter()
        .map(|(n, s)| {
            (
                if n == target {
                    n.replace("mlp1_up", "mlp1")
                } else {
                    n.clone()
                },
                s.clone(),
            )
        })
        .collect();
    let e = TapirConfig::detect(
        &write("renamed.safetensors", &renamed),
        None,
        Temporal::Offline,
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, TrackError::Weights(WeightError::Missing { .. }))
            && msg.contains(target)
            && msg.contains("[2048, 1, 3]"),
        "{msg}"
    );
    let conv = "resnet_torch.block_groups.2.blocks.0.conv_0.weight";
    let reshaped: Vec<_> = tapir
        .iter()
        .map(|(n, s)| {
            (
                n.clone(),
                if n == conv {
                    vec![256, 128, 1, 1]
                } else {
                    s.clone()
                },
            )
        })
        .collect();
    let msg = TapirConfig::detect(
        &write("shape.safetensors", &reshaped),
        None,
        Temporal::Offline,
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains(conv) && msg.contains("[256, 128, 3, 3]") && msg.contains("[256, 128, 1, 1]"),
        "{msg}"
    );
}
