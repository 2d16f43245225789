//! Tracker kernels against their CPU references.

use super::*;

#[test]
fn soft_argmax_matches_its_reference() {
    let (n, f, total) = (3, 4, 6);
    let heat = noise("heat", &[n, f, 32, 32], 0.3);
    // Query 1 sits on frame 2 (= frame0 + 1): its point there is the query.
    let queries = HostTensor::new(
        &[n, 3],
        vec![0.0, 10.0, 20.0, 2.4, 100.0, 50.0, 5.0, 1.0, 2.0],
    );
    let op = SoftArgmax {
        temperature: 20.0,
        threshold: 5.0,
        scale: (8.0, 8.0),
    };
    let mut want = HostTensor::new(&[n, total, 2], vec![0.0; n * total * 2]);
    op.reference(&heat, &queries, &mut want, 1);
    // Start the GPU side from other values: every written frame must change.
    let got_t = Tensor::full(ctx(), &[n, total, 2], -1.0).unwrap();
    op.forward(
        ctx(),
        &heat.to_gpu(ctx()).unwrap(),
        &queries.to_gpu(ctx()).unwrap(),
        &got_t,
        1,
    )
    .unwrap();
    let got_h = HostTensor::from_gpu(ctx(), &got_t).unwrap();
    for q in 0..n {
        for t in 0..total {
            let i = 2 * (q * total + t);
            let (g, w) = (&got_h.data[i..i + 2], &want.data[i..i + 2]);
            if (1..1 + f).contains(&t) {
                assert!(
                    (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
                    "q{q} t{t}: {g:?} vs {w:?}"
                );
            } else {
                assert_eq!(g, [-1.0, -1.0], "frame {t} is outside the pass");
            }
        }
    }
    assert_eq!(
        &got_h.data[2 * (total + 2)..2 * (total + 2) + 2],
        [50.0, 100.0],
        "query frame"
    );
}

#[test]
fn mixer_input_matches_its_reference() {
    let (n, f, total) = (3, 2, 4);
    let grids = [
        noise("g0", &[f, 16, 24, 128], 0.2),
        noise("g1", &[f, 8, 12, 256], 0.2),
        noise("g2", &[f, 4, 6, 256], 0.2),
    ];
    // Positions (initial-resolution pixels) spread beyond the grid so the
    // zero padding is exercised.
    let pos = HostTensor::new(
        &[n, total, 2],
        synthetic::uniform("pos", SEED, n * total * 2)
            .iter()
            .map(|v| 128.0 + v * 150.0)
            .collect(),
    );
    let logits = noise("logits", &[n, total, 2], 3.0);
    let feat = noise("feat", &[n, total, 384], 0.1);
    for sampling in [PatchSampling::Raster, PatchSampling::TorchHeightOnly] {
        let op = MixerInput {
            patch: 7,
            initial: (256, 256),
            sampling,
        };
        let width = op.width(3);
        let mut want = HostTensor::new(&[n, total, width], vec![0.0; n * total * width]);
        let host: Vec<&HostTensor> = grids.iter().collect();
        op.reference(&pos, &logits, &feat, &host, 1, &mut want);
        let state = TrackState {
            pos: pos.to_gpu(ctx()).unwrap(),
            logits: logits.to_gpu(ctx()).unwrap(),
            feat: feat.to_gpu(ctx()).unwrap(),
        };
        let gpu: Vec<Tensor> = grids.iter().map(|g| g.to_gpu(ctx()).unwrap()).collect();
        let out = Tensor::zeros(ctx(), &[n, total, width]).unwrap();
        op.forward(ctx(), &state, &gpu.iter().collect::<Vec<_>>(), 1, &out)
            .unwrap();
        let got = HostTensor::from_gpu(ctx(), &out).unwrap();
        assert_close(&got, &want, 1e-5, &format!("mixer input {sampling:?}"));
        let corr = &want.data[(total + 1) * width + 388..(total + 2) * width];
        assert!(corr.contains(&0.0) && corr.iter().any(|&v| v != 0.0));
    }
}

#[test]
fn temporal_mix_matches_its_reference() {
    let (n, t, c) = (3, 7, 8);
    let x = noise("x", &[n, t, c], 1.0);
    let normed = noise("normed", &[n, t, c], 1.0);
    let w: Vec<HostTensor> = [
        ("w", vec![4 * c, 1, 3]),
        ("b", vec![4 * c]),
        ("w1", vec![4 * c, 1, 3]),
        ("b1", vec![4 * c]),
    ]
    .iter()
    .map(|(k, s)| noise(k, s, 0.5))
    .collect();
    let gw: Vec<Tensor> = w.iter().map(|h| h.to_gpu(ctx()).unwrap()).collect();
    let weights = TemporalWeights::new(gw[0].clone(), gw[1].clone(), gw[2].clone(), gw[3].clone());
    let mut outs = Vec::new();
    for causal in [false, true] {
        let op = TemporalMix { causal };
        let want = op.reference(&normed, &x, [&w[0], &w[1], &w[2], &w[3]]);
        let got = op
            .forward(
                ctx(),
                &normed.to_gpu(ctx()).unwrap(),
                &x.to_gpu(ctx()).unwrap(),
                &weights,
            )
            .unwrap();
        assert_close(
            &HostTensor::from_gpu(ctx(), &got).unwrap(),
            &want,
            1e-5,
            &format!("causal {causal}"),
        );
        outs.push(want);
    }
    // Causality on the GPU kernel itself: changing the last frame of the
    // first track leaves that track's earlier frames bit for bit alone and
    // moves the last one.
    let gpu = |normed: &HostTensor| {
        let y = TemporalMix { causal: true }
            .forward(
                ctx(),
                &normed.to_gpu(ctx()).unwrap(),
                &x.to_gpu(ctx()).unwrap(),
                &weights,
            )
            .unwrap();
        HostTensor::from_gpu(ctx(), &y).unwrap()
    };
    let mut later = normed.clone();
    for v in &mut later.data[(t - 1) * c..t * c] {
        *v += 1.0;
    }
    let (before, after) = (gpu(&normed), gpu(&later));
    assert_eq!(after.data[..(t - 1) * c], before.data[..(t - 1) * c]);
    assert_ne!(
        after.data[(t - 1) * c..t * c],
        before.data[(t - 1) * c..t * c]
    );
    // The offline mix does read later frames.
    assert_ne!(outs[0].data, outs[1].data);
}

#[test]
fn fused_cost_volume_head_matches_the_conv_references() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("head.safetensors");
    let list: Vec<(String, Vec<usize>)> = TapirConfig::new(TapirVariant::Tapir, Temporal::Offline)
        .tensors()
        .into_iter()
        .filter(|(n, _)| n.starts_with("torch_cost_volume_track_mods"))
        .collect();
    assert_eq!(list.len(), 10);
    synthetic::write_checkpoint(&path, &list, SEED).unwrap();
    let head = CostVolumeHead::load(ctx(), &Weights::open(&path).unwrap()).unwrap();
    // 32x32 (the 256 grid) and a size that leaves partial tiles.
    for shape in [[5, 32, 32], [3, 20, 28]] {
        let cost = noise(&format!("cost{shape:?}"), &shape, 1.0);
        let (heat, occ) = head
            .forward_maps(ctx(), &cost.to_gpu(ctx()).unwrap())
            .unwrap();
        let (want_heat, want_occ) = head.reference(&cost);
        assert_close(
            &HostTensor::from_gpu(ctx(), &heat).unwrap(),
            &want_heat,
            1e-5,
            "heatmap",
        );
        assert_close(
            &HostTensor::from_gpu(ctx(), &occ).unwrap(),
            &want_occ,
            1e-5,
            "occlusion logits",
        );
    }
}

#[test]
fn causal_steps_equal_the_causal_convolution_over_the_sequence() {
    let (n, t, c) = (2, 5, 8);
    let x = noise("sx", &[n, t, c], 1.0);
    let normed = noise("snormed", &[n, t, c], 1.0);
    let w: Vec<HostTensor> = [
        ("sw", vec![4 * c, 1, 3]),
        ("sb", vec![4 * c]),
        ("sw1", vec![4 * c, 1, 3]),
        ("sb1", vec![4 * c]),
    ]
    .iter()
    .map(|(k, s)| noise(k, s, 0.5))
    .collect();
    let op = TemporalMix { causal: true };
    let want = op.reference(&normed, &x, [&w[0], &w[1], &w[2], &w[3]]);
    let packed = TemporalMix::pack_step_weights([&w[0].data, &w[1].data, &w[2].data, &w[3].data]);
    let packed = Tensor::from_slice(ctx(), &packed, &[4 * c, 8]).unwrap();
    let state = (
        Tensor::zeros(ctx(), &[n, 2, c]).unwrap(),
        Tensor::zeros(ctx(), &[n, 2, 4 * c]).unwrap(),
    );
    let frame = |h: &HostTensor, f: usize| {
        let v: Vec<f32> = (0..n)
            .flat_map(|s| h.data[(s * t + f) * c..(s * t + f + 1) * c].to_vec())
            .collect();
        HostTensor::new(&[n, c], v)
    };
    for f in 0..t {
        let got = op
            .forward_step(
                ctx(),
                &frame(&normed, f).to_gpu(ctx()).unwrap(),
                &frame(&x, f).to_gpu(ctx()).unwrap(),
                &packed,
                (&state.0, &state.1),
            )
            .unwrap();
        assert_close(
            &HostTensor::from_gpu(ctx(), &got).unwrap(),
            &frame(&want, f),
            1e-5,
            &format!("frame {f}"),
        );
    }
}
