//! Bakes the rpaths of the pinned native libraries (laid out under `.deps/`
//! by `tools/setup.sh`) into every binary and test, so nothing needs
//! LD_LIBRARY_PATH.
fn main() {
    let root = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    for dir in ["libtorch/lib", "mujoco"] {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{root}/.deps/{dir}");
    }
    // With the full (CUDA) wheel set, keep libtorch_cuda linked even though no
    // symbol of it is referenced directly: it registers the CUDA backend.
    let key = std::fs::read_to_string(format!("{root}/.deps/KEY")).unwrap_or_default();
    if key.contains("-full-") {
        println!("cargo:rustc-link-search=native={root}/.deps/libtorch/lib");
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
    println!("cargo:rustc-env=DRIVE_REPO_ROOT={root}");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=.deps/KEY");
}
