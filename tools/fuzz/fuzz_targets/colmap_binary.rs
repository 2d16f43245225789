//! Fuzz target `colmap_binary`: see tools/fuzz/harness.rs.
#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run("colmap_binary", data));
