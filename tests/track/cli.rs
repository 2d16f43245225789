//! The `track` command end to end.

use super::*;

#[test]
fn track_command_writes_every_output_and_reuses_them() {
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("tapir.safetensors");
    synthetic::write_checkpoint(
        &weights,
        &TapirConfig::new(TapirVariant::Tapir, Temporal::Offline).tensors(),
        SEED,
    )
    .unwrap();
    let frames = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tapir/orbit_256x256");
    let out = dir.path().join("out");
    let run = || {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_splatting-tapir"))
            .args(["track", "--weights"])
            .arg(&weights)
            .args([
                "--num-points",
                "20",
                "--seed",
                "4",
                "--max-frames",
                "3",
                "--out",
            ])
            .arg(&out)
            .arg(&frames)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    run();
    let npy = |name: &str| {
        splatting_tapir::npy::decode_f32(&std::fs::read(out.join(name)).unwrap()).unwrap()
    };
    assert_eq!(npy("tracks.npy").0, vec![20, 3, 2]);
    assert_eq!(npy("occlusion.npy").0, vec![20, 3]);
    assert_eq!(npy("expected_dist.npy").0, vec![20, 3]);
    let (qs, q) = npy("queries.npy");
    assert_eq!(qs, vec![20, 3]);
    assert_eq!(
        q,
        QuerySpec::Uniform { count: 20, seed: 4 }
            .generate(3, ImageSize::new(256, 256))
            .iter()
            .flat_map(Query::tyx)
            .collect::<Vec<_>>()
    );
    let visible = std::fs::read(out.join("visible.npy")).unwrap();
    assert!(String::from_utf8_lossy(&visible[..80]).contains("'descr': '|b1'"));
    for f in 0..3 {
        assert!(out.join(format!("overlay/frame_{f:06}.png")).exists());
    }
    let strip = image::open(out.join("overlay_strip.png")).unwrap();
    assert_eq!((strip.width(), strip.height()), (3 * 256 + 2 * 4, 256));
    let stamp = std::fs::metadata(out.join("tracks.npy"))
        .unwrap()
        .modified()
        .unwrap();
    assert!(run().contains("reusing"));
    assert_eq!(
        std::fs::metadata(out.join("tracks.npy"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );
}
