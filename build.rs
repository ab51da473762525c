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
    embed_stdlib(&root);
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=.deps/KEY");
}

/// Writes `$OUT_DIR/stdlib.rs`: a `&[(module name, source)]` list of every
/// `stdlib/**/*.rhai`, so the binary carries its standard library.
fn embed_stdlib(root: &str) {
    fn walk(dir: &std::path::Path, base: &std::path::Path, out: &mut Vec<(String, String)>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for path in paths {
            if path.is_dir() {
                walk(&path, base, out);
            } else if path.extension().is_some_and(|e| e == "rhai") {
                let name = path.strip_prefix(base).unwrap().with_extension("");
                out.push((name.display().to_string(), path.display().to_string()));
            }
        }
    }
    let base = std::path::Path::new(root).join("stdlib");
    let mut modules = Vec::new();
    walk(&base, &base, &mut modules);
    let mut code = String::from("&[\n");
    for (name, path) in modules {
        code += &format!("    ({name:?}, include_str!({path:?})),\n");
    }
    code += "]\n";
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("stdlib.rs"), code).expect("write stdlib.rs");
    println!("cargo:rerun-if-changed=stdlib");
}
