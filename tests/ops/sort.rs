//! The exclusive scan and the radix sort against CPU references: random
//! keys with many ties (so stability shows), sizes around the block size
//! and over 4 M keys.

use rand::{Rng, SeedableRng};
use splatting_tapir::gpu::Tensor;
use splatting_tapir::ops::{ExclusiveScan, RadixSort};

use crate::common::ctx;

fn words(n: usize, max: u32, seed: u64) -> Vec<u32> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(0..=max)).collect()
}

#[test]
fn scan_matches_reference_across_block_boundaries() {
    for (n, seed) in [
        (1, 1),
        (1023, 2),
        (1024, 3),
        (1025, 4),
        (300_000, 5),
        (1_500_000, 6),
    ] {
        let data = words(n, 9, seed);
        let t = Tensor::from_u32(ctx(), &data, &[n]).unwrap();
        ExclusiveScan.forward(ctx(), &t, n).unwrap();
        let got = t.to_u32_vec(ctx()).unwrap();
        assert_eq!(got, ExclusiveScan.reference(&data), "n = {n}");
    }
    // Only the first n words are touched.
    let data = words(2000, 5, 7);
    let t = Tensor::from_u32(ctx(), &data, &[2000]).unwrap();
    ExclusiveScan.forward(ctx(), &t, 1500).unwrap();
    let got = t.to_u32_vec(ctx()).unwrap();
    assert_eq!(got[..1500], ExclusiveScan.reference(&data[..1500])[..]);
    assert_eq!(got[1500..], data[1500..]);
    assert!(ExclusiveScan.forward(ctx(), &t, 2001).is_err());
}

#[test]
fn radix_sort_is_a_stable_sort() {
    for (n, bits, max, seed) in [
        (0, 32, 0, 1),
        (1, 32, u32::MAX, 2),
        (1000, 8, 200, 3),
        (1025, 12, 4095, 4),
        // Past one block of the CPU layout (2048 keys, runs of 256).
        (2049, 16, 9, 8),
        (6_000, 4, 15, 9),
        (70_001, 32, 5000, 5), // many ties
        (100_000, 32, u32::MAX, 6),
        (4_200_000, 32, u32::MAX, 7), // over 4 M keys
    ] {
        let keys = words(n, max, seed);
        let values: Vec<u32> = (0..n as u32).collect();
        let sort = RadixSort { bits };
        // Tensors hold at least one word.
        let pad = |v: &[u32]| if v.is_empty() { vec![0] } else { v.to_vec() };
        let kt = Tensor::from_u32(ctx(), &pad(&keys), &[n.max(1)]).unwrap();
        let vt = Tensor::from_u32(ctx(), &pad(&values), &[n.max(1)]).unwrap();
        let (sk, sv) = sort.forward(ctx(), &kt, &vt, n).unwrap();
        let (want_k, want_v) = sort.reference(&keys, &values);
        let got_k = sk.to_u32_vec(ctx()).unwrap();
        let got_v = sv.to_u32_vec(ctx()).unwrap();
        assert_eq!(got_k[..n], want_k[..], "keys, n = {n}");
        assert_eq!(got_v[..n], want_v[..], "values (stability), n = {n}");
    }
}

#[test]
fn sorting_on_fewer_bits_keeps_an_earlier_order() {
    // Depth order first, then tile order on 8 bits: each tile stays in depth order.
    let n = 50_000;
    let depth = words(n, u32::MAX, 11);
    let tile = words(n, 200, 12);
    let idx: Vec<u32> = (0..n as u32).collect();
    let d = Tensor::from_u32(ctx(), &depth, &[n]).unwrap();
    let i = Tensor::from_u32(ctx(), &idx, &[n]).unwrap();
    let (_, by_depth) = RadixSort { bits: 32 }.forward(ctx(), &d, &i, n).unwrap();
    let order = by_depth.to_u32_vec(ctx()).unwrap();
    let tiles: Vec<u32> = order.iter().map(|&k| tile[k as usize]).collect();
    let t = Tensor::from_u32(ctx(), &tiles, &[n]).unwrap();
    let (_, by_tile) = RadixSort { bits: 8 }
        .forward(ctx(), &t, &by_depth, n)
        .unwrap();
    let got = by_tile.to_u32_vec(ctx()).unwrap();
    for w in got.windows(2) {
        let (a, b) = (w[0] as usize, w[1] as usize);
        assert!(
            tile[a] < tile[b] || (tile[a] == tile[b] && (depth[a], a) <= (depth[b], b)),
            "order broken between {a} and {b}"
        );
    }
}
