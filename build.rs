//! Links the system OpenBLAS, which provides the BLAS and LAPACK symbols that clarabel's SDP cone calls.
fn main() {
    println!("cargo:rerun-if-env-changed=SPLATTING_TAPIR_BLAS_LIB");
    let lib = std::env::var("SPLATTING_TAPIR_BLAS_LIB").unwrap_or_else(|_| "openblas".to_string());
    println!("cargo:rustc-link-lib={lib}");
}
