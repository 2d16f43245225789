//! Fuzz target `tum_file_list`: see tools/fuzz/harness.rs.
#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run("tum_file_list", data));
