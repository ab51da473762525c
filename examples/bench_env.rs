//! `cargo run --example bench_env -- [options]`: the `drive bench env`
//! benchmark (see `drive::bench::env`) before the CLI dispatches to it.

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    drive::bench::env::run(&args)
}
