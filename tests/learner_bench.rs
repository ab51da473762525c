//! `drive bench learner` without the CLI: runs the benchmark on demand.
//!
//! ```text
//! DRIVE_BENCH_ARGS="--iters 3 --threads 2" cargo test --release --test learner_bench -- --ignored --nocapture
//! ```

/// A tiny smoke run (B=2, L=3, one iteration, no reference): the bench code
/// works end to end.
#[test]
fn bench_learner_smoke() {
    let args: Vec<String> = ["--iters", "1", "--B", "2", "--L", "3", "--no-reference"].iter().map(|s| s.to_string()).collect();
    drive::bench::learner::run(&args).unwrap();
}

/// The real benchmark (paper sizes, with the PyTorch reference).
#[test]
#[ignore]
fn bench_learner() {
    let args: Vec<String> =
        std::env::var("DRIVE_BENCH_ARGS").unwrap_or_default().split_whitespace().map(str::to_string).collect();
    drive::bench::learner::run(&args).unwrap();
}
