//! Runs every `tests/scripts/**/*.rhai` as its own test case, each in a
//! fresh runtime with small sandbox limits, on the CPU, seed 0.
//!
//! ```text
//! cargo test --test script_fixtures               # all
//! cargo test --test script_fixtures -- env/       # names containing `env/`
//! cargo test --test script_fixtures -- --list
//! ```
//!
//! A case passes when the script runs to the end. Files whose name starts
//! with `_` are helper modules for `import`, not cases. Leading `//` lines
//! may set up a case:
//!
//! - `// expect-error: TEXT`: the script must fail and its error report
//!   (message, `--> file:line:col`, source line) must contain TEXT (the
//!   line may repeat: each TEXT must appear);
//! - `// max-operations: N`: the operation limit (default 200 million);
//! - `// set: key=value key=value`: as `drive run --set`.

use drive::runtime::{Limits, Output, Runtime, RuntimeOptions};
use drive::settings::Settings;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::rc::Rc;
use std::time::Instant;

const DEFAULT_MAX_OPERATIONS: u64 = 200_000_000;
/// The size limit of one tensor in fixtures (2^26, 256 MiB as float32), so
/// cases can probe it cheaply.
const FIXTURE_MAX_TENSOR_ELEMENTS: u64 = 1 << 26;

/// The set-up a fixture asks for in its leading comments.
#[derive(Default)]
struct Header {
    /// Each must appear in the error report.
    expect_error: Vec<String>,
    max_operations: Option<u64>,
    settings: Vec<String>,
}

fn parse_header(text: &str) -> Result<Header, String> {
    let mut header = Header::default();
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let Some(comment) = line.strip_prefix("//") else {
            break;
        };
        let comment = comment.trim_start_matches(['/', '!']).trim();
        if let Some(v) = comment.strip_prefix("expect-error:") {
            header.expect_error.push(v.trim().to_string());
        } else if let Some(v) = comment.strip_prefix("max-operations:") {
            header.max_operations = Some(
                v.trim()
                    .replace('_', "")
                    .parse()
                    .map_err(|e| format!("bad `max-operations:` header: {e}"))?,
            );
        } else if let Some(v) = comment.strip_prefix("set:") {
            header
                .settings
                .extend(v.split_whitespace().map(str::to_string));
        }
    }
    Ok(header)
}

fn discover(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            discover(&path, out);
        } else if path.extension().is_some_and(|e| e == "rhai")
            && !path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('_'))
        {
            out.push(path);
        }
    }
}

/// Runs one case; `Err` carries what to print under its failure.
fn run_case(path: PathBuf, run_dir: PathBuf) -> Result<(), String> {
    let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read: {e}"))?;
    let header = parse_header(&text)?;
    let settings =
        Settings::parse(&header.settings).map_err(|e| format!("bad `set:` header: {e}"))?;
    let output = Rc::new(RefCell::new(String::new()));
    drive::device::set_default_device(tch::Device::Cpu);
    drive::device::set_seed(0);
    let rt = Runtime::new(RuntimeOptions {
        limits: Limits {
            max_operations: header.max_operations.unwrap_or(DEFAULT_MAX_OPERATIONS),
            max_call_depth: 128,
            max_expr_depth: 64,
            max_string_size: 1 << 20,
            max_array_size: 1_000_000,
            max_map_size: 100_000,
            max_tensor_elements: FIXTURE_MAX_TENSOR_ELEMENTS,
        },
        stdlib_dir: None,
        settings,
        seed: 0,
        run_dir: Some(run_dir),
        script_stem: None,
        output: Output::Capture(output.clone()),
        permissions: None,
    });
    let result = rt.run_file(&path);
    let captured = output.borrow().clone();
    let with_output = |msg: String| {
        if captured.is_empty() {
            msg
        } else {
            format!("---- output ----\n{captured}---- end of output ----\n{msg}")
        }
    };
    match result {
        Ok(_) if header.expect_error.is_empty() => Ok(()),
        Err(e) if header.expect_error.is_empty() => Err(with_output(e.to_string())),
        Ok(_) => Err(with_output(format!(
            "expected an error containing `{}`, but the script ran to the end",
            header.expect_error.join("` and `")
        ))),
        Err(e) => {
            let report = e.to_string();
            match header
                .expect_error
                .iter()
                .find(|x| !report.contains(x.as_str()))
            {
                None => Ok(()),
                Some(missing) => Err(with_output(format!(
                    "expected the error to contain `{missing}`, got:\n{report}"
                ))),
            }
        }
    }
}

fn main() -> ExitCode {
    let mut filters = Vec::new();
    let (mut list, mut exact, mut ignored_only, mut nocapture) = (false, false, false, false);
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--list" => list = true,
            "--exact" => exact = true,
            "--ignored" => ignored_only = true,
            "--nocapture" | "--show-output" => nocapture = true,
            // libtest options that take a value.
            "--test-threads" | "--format" | "--color" | "--logfile" | "--skip" | "-Z" => {
                args.next();
            }
            flag if flag.starts_with('-') => {}
            filter => filters.push(filter.to_string()),
        }
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    if let Err(e) = std::env::set_current_dir(&root) {
        eprintln!("cannot enter {}: {e}", root.display());
        return ExitCode::FAILURE;
    }
    let mut files = Vec::new();
    discover(Path::new("tests/scripts"), &mut files);
    let name_of = |p: &Path| p.strip_prefix("tests").unwrap_or(p).display().to_string();
    let total = files.len();
    let selected: Vec<PathBuf> = files
        .into_iter()
        .filter(|p| {
            let name = name_of(p);
            filters.is_empty()
                || filters.iter().any(|f| {
                    if exact {
                        name == *f
                    } else {
                        name.contains(f.as_str())
                    }
                })
        })
        .collect();
    if list {
        for p in &selected {
            println!("{}: test", name_of(p));
        }
        return ExitCode::SUCCESS;
    }
    // No fixture is #[ignore]d: `--ignored` runs nothing.
    let selected = if ignored_only { Vec::new() } else { selected };
    let filtered_out = total - selected.len();
    println!("\nrunning {} tests", selected.len());
    let started = Instant::now();
    let scratch = std::env::temp_dir().join(format!("drive-fixtures-{}", std::process::id()));
    let mut failures = Vec::new();
    for (i, path) in selected.iter().enumerate() {
        let name = name_of(path);
        let run_dir = scratch.join(i.to_string());
        let case_started = Instant::now();
        let thread_path = path.clone();
        let thread_dir = run_dir.clone();
        let outcome = std::thread::Builder::new()
            .name(name.clone())
            .stack_size(256 << 20)
            .spawn(move || run_case(thread_path, thread_dir))
            .map_err(|e| format!("cannot start the test thread: {e}"))
            .and_then(|h| {
                h.join().unwrap_or_else(|panic| {
                    let msg = panic
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "(no message)".into());
                    Err(format!(
                        "panicked (a bug in drive, never in the script): {msg}"
                    ))
                })
            });
        let secs = case_started.elapsed().as_secs_f64();
        let timing = if secs >= 1.0 {
            format!(" ({secs:.1}s)")
        } else {
            String::new()
        };
        match outcome {
            Ok(()) => {
                println!("test {name} ... ok{timing}");
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            Err(report) => {
                println!("test {name} ... FAILED{timing}");
                if nocapture {
                    println!("{report}");
                }
                failures.push((name, report));
            }
        }
    }
    if failures.is_empty() {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    let secs = started.elapsed().as_secs_f64();
    if !failures.is_empty() {
        println!("\nfailures:\n");
        for (name, report) in &failures {
            println!("---- {name} ----\n{report}\n");
        }
        println!("failures:");
        for (name, _) in &failures {
            println!("    {name}");
        }
    }
    let passed = selected.len() - failures.len();
    println!(
        "\ntest result: {}. {passed} passed; {} failed; 0 ignored; 0 measured; {filtered_out} filtered out; finished in {secs:.2}s\n",
        if failures.is_empty() { "ok" } else { "FAILED" },
        failures.len()
    );
    if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
