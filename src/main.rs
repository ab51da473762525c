//! The `drive` binary; everything lives in [`drive::cli`].
fn main() {
    std::process::exit(drive::cli::main());
}
