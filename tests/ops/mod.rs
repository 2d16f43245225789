//! The kernel library: every op against its CPU reference.

mod attention;
mod conv;
mod elementwise;
mod layout;
mod matmul;
mod poison;
mod reduce;
mod resample;
mod sort;
