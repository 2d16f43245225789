//! Seeded randomness and hashing for production code (query sampling,
//! cache keys) and the test-weight generator alike: SplitMix64 streams and
//! FNV-1a, both simple enough for the Python tools to reproduce bit for bit.

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

/// FNV-1a over the bytes of `s`.
pub fn fnv1a(s: &str) -> u64 {
    fnv1a_bytes(s.as_bytes())
}

/// FNV-1a over `bytes`.
pub fn fnv1a_bytes(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(FNV_OFFSET, |h, &b| (h ^ b as u64).wrapping_mul(FNV_PRIME))
}

/// The `i`-th SplitMix64 output of a stream starting at `state`.
pub fn splitmix64(state: u64, i: u64) -> u64 {
    let mut z = state.wrapping_add(i.wrapping_add(1).wrapping_mul(GOLDEN));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `i`-th value of the stream as a float in [0, 1), exact in f32.
pub fn unit_f32(state: u64, i: u64) -> f32 {
    (splitmix64(state, i) >> 40) as f32 / (1u32 << 24) as f32
}
