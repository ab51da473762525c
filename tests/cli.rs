//! The `drive` binary end to end: version, check, run, --set, doc, bench.

mod child;

use child::{drive, text};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    child::scratch("cli", name)
}

fn write(dir: &Path, name: &str, body: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, body).unwrap();
    path.display().to_string()
}

#[test]
fn version_lists_native_libraries_and_devices() {
    let out = drive(&["--version"]);
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    assert!(
        stdout.starts_with(&format!("drive {}\n", env!("CARGO_PKG_VERSION"))),
        "{stdout}"
    );
    assert!(stdout.contains("libtorch 2.13.0"), "{stdout}");
    assert!(stdout.contains("MuJoCo 3.17.0"), "{stdout}");
    assert!(stdout.contains("devices: cpu"), "{stdout}");
}

#[test]
fn check_reports_file_line_col_and_source_line() {
    let dir = scratch("check-bad");
    let bad = write(&dir, "bad.rhai", "let a = 1;\nprint(b);\n");
    let out = drive(&["check", &bad]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(stderr.contains(&format!("--> {bad}:2:7")), "{stderr}");
    assert!(stderr.contains("Undefined variable: b"), "{stderr}");
    assert!(stderr.contains("2 | print(b);"), "{stderr}");

    let syntax = write(&dir, "syntax.rhai", "let a = 1;\n\nlet b = (a + ;\n");
    let out = drive(&["check", &syntax]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(stderr.contains(&format!("{syntax}:3:")), "{stderr}");
    assert!(stderr.contains("let b = (a + ;"), "{stderr}");
}

#[test]
fn check_compiles_imports_without_running() {
    let dir = scratch("check-ok");
    write(&dir, "helper.rhai", "fn f(x) { x + 1 }\n");
    let main = write(
        &dir,
        "main.rhai",
        "import \"helper\" as h;\nimport \"util\" as u;\nthrow \"check must not run this\";\n",
    );
    let out = drive(&["check", &main]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("(3 files compiled)"),
        "{}",
        text(&out.stdout)
    );

    write(&dir, "broken.rhai", "fn f(x) { x + }\n");
    let uses_broken = write(&dir, "uses.rhai", "import \"broken\" as b;\n");
    let out = drive(&["check", &uses_broken]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("broken.rhai:1:"),
        "{}",
        text(&out.stderr)
    );

    let missing = write(
        &dir,
        "missing.rhai",
        "\nimport \"nowhere_to_be_found\" as m;\n",
    );
    let out = drive(&["check", &missing]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("module `nowhere_to_be_found` not found"),
        "{stderr}"
    );
    assert!(stderr.contains(&format!("{missing}:2:")), "{stderr}");
}

#[test]
fn run_on_a_missing_file_fails_clearly() {
    let out = drive(&["run", "/no/such/dir/script.rhai"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("cannot read script /no/such/dir/script.rhai: no such file"),
        "{stderr}"
    );
}

#[test]
fn run_reports_syntax_and_runtime_errors_with_location() {
    let dir = scratch("run-errors");
    let syntax = write(&dir, "syntax.rhai", "print(\"a\");\nlet = 3;\n");
    let out = drive(&["run", &syntax]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stdout).is_empty(),
        "nothing runs when it does not compile"
    );
    assert!(
        text(&out.stderr).contains(&format!("{syntax}:2:")),
        "{}",
        text(&out.stderr)
    );

    let runtime = write(
        &dir,
        "runtime.rhai",
        "print(\"before\");\nlet t = zeros([2, 3]);\nlet u = t.matmul(t);\nprint(\"after\");\n",
    );
    let out = drive(&["run", &runtime]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(text(&out.stdout), "before\n");
    let stderr = text(&out.stderr);
    assert!(stderr.contains("Tensor.matmul"), "{stderr}");
    assert!(stderr.contains(&format!("--> {runtime}:3:")), "{stderr}");
    assert!(stderr.contains("3 | let u = t.matmul(t);"), "{stderr}");

    let assert_fails = write(
        &dir,
        "assert.rhai",
        "let x = 1;\n\nassert(x == 2, \"x is two\");\n",
    );
    let out = drive(&["run", &assert_fails]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("assertion failed: x is two"), "{stderr}");
    assert!(
        stderr.contains(&format!("--> {assert_fails}:3:1")),
        "{stderr}"
    );
}

#[test]
fn operation_limit_stops_a_runaway_loop() {
    let dir = scratch("runaway");
    let script = write(&dir, "loop.rhai", "let n = 0;\nwhile true { n += 1; }\n");
    let out = drive(&["run", &script, "--max-operations", "10000"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("exceeded its operation limit of 10000 operations"),
        "{stderr}"
    );
    assert!(stderr.contains(&format!("--> {script}:2:")), "{stderr}");
}

#[test]
fn set_values_reach_the_script_typed() {
    let dir = scratch("set");
    let script = write(
        &dir,
        "set.rhai",
        "print(type_of(steps));\nprint(steps * 2);\nprint(setting(\"lr\", 0.1));\nprint(type_of(fast));\nprint(setting(\"env.task\", \"none\"));\nprint(name);\n",
    );
    let out = drive(&[
        "run",
        &script,
        "--set",
        "steps=21",
        "--set",
        "lr=1",
        "--set",
        "fast=true",
        "--set",
        "env.task=cheetah-run",
        "--set",
        "name='12'",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(text(&out.stdout), "i64\n42\n1.0\nbool\ncheetah-run\n12\n");
    assert!(
        !text(&out.stderr).contains("never read"),
        "{}",
        text(&out.stderr)
    );

    // A key the script never reads is most likely a typo: warn.
    let out = drive(&[
        "run",
        &script,
        "--set",
        "steps=1",
        "--set",
        "fast=false",
        "--set",
        "stpes=3",
        "--set",
        "name=x",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("--set stpes=... was never read"),
        "{stderr}"
    );

    // Malformed settings are usage errors.
    let out = drive(&["run", &script, "--set", "novalue"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("expected key=value"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn seed_device_and_run_dir_reach_the_script() {
    let dir = scratch("ctx");
    let run_dir = dir.join("out");
    let script = write(
        &dir,
        "ctx.rhai",
        "print(seed());\nprint(device());\nprint(run_dir());\n",
    );
    let out = drive(&[
        "run",
        &script,
        "--seed",
        "42",
        "--device",
        "cpu",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        text(&out.stdout),
        format!("42\ncpu\n{}\n", run_dir.display())
    );
    assert!(run_dir.is_dir());

    let out = drive(&["run", &script, "--device", "tpu"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("unknown device `tpu`"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn doc_lists_every_registered_function_with_its_docs() {
    let rt = drive::runtime::Runtime::new(Default::default());
    let names = rt.function_names();
    assert!(
        names.len() > 100,
        "only {} functions registered",
        names.len()
    );
    let out = drive(&["doc"]);
    assert!(out.status.success());
    let doc = text(&out.stdout);
    for name in &names {
        let key = name.trim_start_matches("get$").trim_start_matches("set$");
        assert!(
            doc.contains(&format!("### `{key}`")),
            "`drive doc` misses {name}"
        );
    }
    // Every registered function says what it does (`///` comments).
    let undocumented: Vec<String> = drive::script::docs::functions(rt.engine())
        .into_iter()
        .filter(|f| {
            f.doc_comments
                .iter()
                .all(|c| c.trim_start_matches('/').trim().is_empty())
        })
        .map(|f| f.signature)
        .collect();
    assert!(
        undocumented.is_empty(),
        "functions without doc comments: {undocumented:#?}"
    );
    for expected in [
        "### `sigmoid`",
        "### `setting`",
        "### `assert_close`",
        "### Tensor",
        "`.shape -> array",
        "### module `util`",
        "- `util::mean(xs)`: The mean of an array of numbers",
    ] {
        assert!(doc.contains(expected), "`drive doc` lacks {expected}");
    }
    for rust_name in [
        "ApiResult",
        "ScriptEnv",
        "AgentHandle",
        "WorldModelHandle",
        "CheckpointHandle",
    ] {
        assert!(
            !doc.contains(rust_name),
            "the Rust type name {rust_name} leaks into the docs"
        );
    }
    assert!(
        doc.contains("`reset(e: Env) -> map`"),
        "handles go by their script names"
    );

    let out = drive(&["doc", "logsumexp"]);
    let filtered = text(&out.stdout);
    assert!(filtered.contains("### `logsumexp`"), "{filtered}");
    assert!(!filtered.contains("### `matmul`"), "{filtered}");

    let out = drive(&["doc", "--json"]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("doc --json is JSON");
    let listed = json["functions"].as_array().unwrap().len();
    assert_eq!(listed, drive::script::docs::functions(rt.engine()).len());
}

#[test]
fn bench_dispatch_reports_unknown_benches() {
    let out = drive(&["bench", "no-such-bench"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("unknown bench `no-such-bench`"), "{stderr}");
    assert!(
        stderr.contains("env") && stderr.contains("learner"),
        "{stderr}"
    );
}

#[test]
fn no_command_prints_help() {
    let out = drive::<&str>(&[]);
    assert_eq!(out.status.code(), Some(2));
    let all = text(&out.stdout) + text(&out.stderr).as_str();
    for command in ["run", "repl", "check", "doc", "bench", "sweep", "report"] {
        assert!(all.contains(command), "{all}");
    }
}

/// Starts `drive run script`, waits for its first stdout line, sends
/// `signal`, and returns (exit code, stdout, stderr).
fn interrupt(script: &str, signal: &str) -> (Option<i32>, String, String) {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_drive"))
        .args(["run", script])
        .env_remove("RUST_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    assert_eq!(first, "started\n");
    child::send_signal(&child, signal);
    let (code, rest, stderr) = child::finish(&mut child, &mut stdout);
    (code, first + rest.as_str(), stderr)
}

#[test]
fn ctrl_c_stops_a_running_script_cleanly() {
    let dir = scratch("sigint");
    let script = write(
        &dir,
        "spin.rhai",
        "print(\"started\");\nlet n = 0;\nloop { n += 1; }\n",
    );
    let (code, _, stderr) = interrupt(&script, "-INT");
    assert_eq!(code, Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted (Ctrl-C / SIGTERM); stopped between operations"),
        "{stderr}"
    );
    // Wherever it was when the signal came (line 2 or the loop on line 3).
    assert!(stderr.contains(&format!("--> {script}:")), "{stderr}");

    // SIGTERM (a batch scheduler's stop) is handled the same way; the exit
    // status names it: 128 + 15.
    let (code, _, stderr) = interrupt(&script, "-TERM");
    assert_eq!(code, Some(143), "{stderr}");
    assert!(stderr.contains("drive: SIGTERM received"), "{stderr}");
}

#[test]
fn a_script_that_handles_interrupts_finishes_its_own_way() {
    let dir = scratch("sigint-handled");
    let script = write(
        &dir,
        "save.rhai",
        "handle_interrupts(true);\nprint(\"started\");\nwhile !interrupted() { }\nprint(\"saved\");\n",
    );
    // It saved and stopped, but did not finish: 130 for SIGINT, 143 for
    // SIGTERM, so a sweep or Slurm can tell "interrupted" from "finished".
    let (code, stdout, stderr) = interrupt(&script, "-INT");
    assert_eq!(code, Some(130), "{stderr}");
    assert_eq!(stdout, "started\nsaved\n");
    let (code, stdout, stderr) = interrupt(&script, "-TERM");
    assert_eq!(code, Some(143), "{stderr}");
    assert_eq!(stdout, "started\nsaved\n");
}

#[test]
fn stdlib_override_folder_comes_before_the_embedded_one() {
    let dir = scratch("stdlib");
    let lib = dir.join("lib");
    std::fs::create_dir_all(&lib).unwrap();
    write(&lib, "util.rhai", "fn mean(xs) { -1.0 }\n");
    let script = write(
        &dir,
        "s.rhai",
        "import \"util\" as u;\nprint(u::mean([1.0, 3.0]));\n",
    );
    let out = drive(&["run", &script]);
    assert_eq!(text(&out.stdout), "2.0\n", "{}", text(&out.stderr));
    let out = drive(&["run", &script, "--stdlib", lib.to_str().unwrap()]);
    assert_eq!(text(&out.stdout), "-1.0\n", "{}", text(&out.stderr));
}

#[test]
fn every_script_and_stdlib_module_compiles() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for dir in ["scripts", "stdlib"] {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "rhai"))
            .collect();
        paths.sort();
        for path in paths {
            let out = drive(&["check", path.to_str().unwrap()]);
            assert!(
                out.status.success(),
                "{}:\n{}",
                path.display(),
                text(&out.stderr)
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 2,
        "scripts/walker.rhai and stdlib/util.rhai at least"
    );
}

#[test]
fn logging_follows_verbosity_and_rust_log() {
    let dir = scratch("log");
    let script = write(
        &dir,
        "log.rhai",
        "info(\"hello from the script\");\nwarn(\"careful\");\n",
    );
    let out = drive(&["run", &script]);
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("hello from the script") && stderr.contains("careful"),
        "{stderr}"
    );
    assert!(!stderr.contains("DEBUG"), "{stderr}");

    let out = drive(&["run", &script, "-v", "--device", "cpu"]);
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("DEBUG") && stderr.contains("device cpu, seed 0"),
        "{stderr}"
    );

    let out = Command::new(env!("CARGO_BIN_EXE_drive"))
        .args(["run", &script])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert!(
        !stderr.contains("hello from the script") && stderr.contains("careful"),
        "{stderr}"
    );
}

/// A recursion whose every level sits in the deepest expression a function
/// allows, at the deepest `--max-call-depth` accepted: the call-depth limit
/// stops it with a clear error before the native stack overflows (exit 134);
/// a deeper limit than the stack holds is refused up front.
#[test]
fn call_depth_is_capped_below_the_native_stack() {
    let dir = scratch("call-depth");
    let nest =
        |levels: usize| (0..levels).fold("r(n + 1)".to_string(), |e, _| format!("({e} + 1)"));
    let nested = write(
        &dir,
        "nested.rhai",
        &format!("fn r(n) {{ {} }}\nr(0);\n", nest(27)),
    );
    // Through a closure a native function calls, nested as deep as a closure allows.
    let closure = write(
        &dir,
        "closure.rhai",
        &format!("fn r(n) {{ no_grad(|| {}) }}\nr(0);\n", nest(20)),
    );
    let max = drive::runtime::MAX_CALL_DEPTH.to_string();
    for script in [&nested, &closure] {
        let out = drive(&["run", script, "--device", "cpu", "--max-call-depth", &max]);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{script}: {stderr}");
        assert!(stderr.contains(&format!("deeper than {max}")), "{stderr}");
    }
    let out = drive(&["run", &nested, "--max-call-depth", "100000000"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr
            .contains("--max-call-depth 100000000 is deeper than the script thread's stack holds"),
        "{stderr}"
    );
}

/// The tensor-size limit: on by default (a 20000 x 100000 result is
/// refused with the function and the shape), configurable, 0 lifts it.
#[test]
fn max_tensor_elements_refuses_huge_tensors() {
    let dir = scratch("tensor-limit");
    let big = write(
        &dir,
        "big.rhai",
        "let a = zeros([20000, 1]);\nlet b = zeros([1, 100000]);\na.matmul(b);\n",
    );
    let out = drive(&["run", &big, "--device", "cpu"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("matmul: the product of [20000, 1] and [1, 100000], [20000, 100000], has 2000000000 elements, more than the limit of 1073741824"),
        "{stderr}"
    );
    let small = write(&dir, "small.rhai", "print(zeros([300, 300]).shape);\n");
    let out = drive(&[
        "run",
        &small,
        "--device",
        "cpu",
        "--max-tensor-elements",
        "1000",
    ]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("zeros: shape [300, 300] has 90000 elements, more than the limit of 1000"),
        "{stderr}"
    );
    let out = drive(&[
        "run",
        &small,
        "--device",
        "cpu",
        "--max-tensor-elements",
        "0",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// The progress line ticks during update phases (updates done of the phase,
/// SPI, ETA), in the plain lines too, not only after each episode: the
/// first phase of a real run is 20 minutes of updates.
#[test]
fn progress_ticks_during_update_phases() {
    let dir = scratch("progress");
    let script = write(
        &dir,
        "loop.rhai",
        "import \"train\" as train;\ntrain::run(train::config(#{}));\n",
    );
    let run_dir = dir.join("run").display().to_string();
    let mut args = vec!["run", &script, "--device", "cpu", "--run-dir", &run_dir];
    let settings = [
        "task=cartpole-balance",
        "pixels=false",
        "steps=200",
        "episode_steps=100",
        "prefill=100",
        "pretrain=4",
        "train_every=100",
        "train_steps=3",
        "batch=4",
        "length=8",
        "eval_every=0",
        "checkpoint_every=0",
        "quiet=true",
        "wm.stoch=4",
        "wm.belief=8",
        "wm.hidden=8",
        "wm.units=16",
        "wm.layers=1",
        "agent.horizon=3",
        "agent.units=16",
        "agent.layers=1",
    ];
    for s in &settings {
        args.extend(["--set", s]);
    }
    let out = Command::new(env!("CARGO_BIN_EXE_drive"))
        .args(&args)
        .env("DRIVE_PROGRESS_PLAIN", "1")
        .env("DRIVE_PROGRESS_INTERVAL", "0")
        .env_remove("DRIVE_STDLIB")
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for phase in [
        "| pretrain 1/4 |",
        "| pretrain 4/4 |",
        "| update 1/3 |",
        "| update 3/3 |",
    ] {
        let line = stderr
            .lines()
            .find(|l| l.contains(phase))
            .unwrap_or_else(|| panic!("no progress line with `{phase}`:\n{stderr}"));
        assert!(line.contains("SPI ") && !line.contains("SPI -"), "{line}");
        assert!(
            line.contains("ETA ") && !line.contains("ETA after"),
            "{line}"
        );
        // Pretraining times the world model's updates only, so before the
        // first training update the ETA is a lower bound and says so.
        let lower = line.contains("ETA at least ");
        assert_eq!(lower, phase.contains("pretrain"), "{line}");
    }
    // One step count and one ETA on every progress line (the plain lines
    // here; the terminal bar shows the same message), and none of the bar's
    // own counts, rates or ETAs, which mislead while updates run.
    let progress: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("cartpole-balance ["))
        .collect();
    assert!(progress.len() > 5, "{stderr}");
    for line in &progress {
        assert_eq!(line.matches("env steps").count(), 1, "{line}");
        assert_eq!(line.matches("ETA").count(), 1, "{line}");
        assert!(!line.contains("/s ") && !line.contains(" eta "), "{line}");
        assert!(line.contains("/200 env steps"), "{line}");
    }
    assert!(
        progress.iter().any(|l| l.contains("| prefill |")),
        "{stderr}"
    );
    assert!(
        progress.iter().any(|l| l.contains("| collect |")),
        "{stderr}"
    );
    // The start lines say where to look and how to resume, and the first
    // training phase projects the wall time.
    for needle in [
        "run folder ",
        "metrics.jsonl",
        "learning_curve.png",
        "resume with: ",
        "--run-dir ",
        "train::load_agent(",
        "projected wall time ",
    ] {
        assert!(stderr.contains(needle), "no `{needle}` in\n{stderr}");
    }
}

/// The permission model: a script writes only inside its run folder and
/// reads only its own folder, its run folder and the paths named on the
/// command line; `--allow-read`, `--allow-write` and `--allow-all` widen it.
/// Every refusal names the path and the flag. The REPL has the same model.
#[test]
fn scripts_touch_only_the_files_they_were_given() {
    let dir = scratch("permissions");
    let outside = dir.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("x.rhai"), "let leaked = 1;\n").unwrap();
    std::fs::write(outside.join("metrics.jsonl"), "{\"a\": 1}\n").unwrap();
    let given = dir.join("given");
    std::fs::create_dir_all(&given).unwrap();
    std::fs::write(given.join("metrics.jsonl"), "{\"a\": 2}\n").unwrap();
    let run = dir.join("scripts/run");
    std::fs::create_dir_all(&run).unwrap();
    std::os::unix::fs::symlink(&outside, run.join("link")).unwrap();
    let o = outside.display();
    let probes = format!(
        r#"
let frame = zeros([2, 2, 3], "uint8");
save_frame(frame, run_dir() + "/inside.png");
let m = assert_err(|| save_frame(frame, "{o}/f.png"), "save_frame: writing {o}/f.png is not allowed");
assert(m.contains("--allow-write {o}"), m);
assert_err(|| save_frame(frame, run_dir() + "/link/f.png"), "writing {o}/f.png is not allowed");
assert_err(|| read_metrics("{o}/metrics.jsonl"), "--allow-read {o}");
assert_err(|| open_run("{o}/run", #{{}}), "open_run: writing");
assert_err(|| replay(#{{ disk: "{o}/store" }}), "replay: writing");
let r = open_run(run_dir(), #{{ a: 1 }});
assert_err(|| r.plot_path("../../x.png"), "must be a relative file name");
assert_err(|| plot_learning_curve(r.metrics_path, "{o}/c.png", "a", "a", "t"), "plot_learning_curve: writing");
assert_err(|| write_text("{o}/t.md", "x"), "write_text: writing");
assert_err(|| plot_figure("{o}/f.png", #{{ panels: [] }}), "plot_figure: writing");
assert_err(|| sweep("{o}/x.rhai", #{{ dir: run_dir() + "/s" }}), "sweep: reading");
assert_err(|| sweep(script_dir() + "/probes.rhai", #{{ dir: "{o}/s" }}), "sweep: writing");
write_text(run_dir() + "/t.md", "inside");
assert(read_metrics(setting("given") + "/metrics.jsonl")[0].a == 2, "a path given with --set is readable");
print("probes ok");
"#
    );
    let script = write(&dir.join("scripts"), "probes.rhai", &probes);
    let run_arg = run.display().to_string();
    let given_arg = format!("given={}", given.display());
    let base = [
        "run",
        &script,
        "--device",
        "cpu",
        "--run-dir",
        &run_arg,
        "--set",
        &given_arg,
    ];
    let out = drive(&base);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(text(&out.stdout).contains("probes ok"));

    // An import that leads out of the script's folder.
    let importer = write(
        &dir.join("scripts"),
        "importer.rhai",
        "import \"../outside/x\" as x;\n",
    );
    let out = drive(&["run", &importer, "--run-dir", &run_arg]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("import \"../outside/x\": reading") && stderr.contains("--allow-read"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("leaked"),
        "the file's text must not be quoted: {stderr}"
    );
    let out = drive(&["check", &importer, "--allow-read", &o.to_string()]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    // The flags widen it.
    let writer = write(
        &dir.join("scripts"),
        "writer.rhai",
        &format!("save_frame(zeros([2, 2, 3], \"uint8\"), \"{o}/w.png\");\n"),
    );
    let out_arg = o.to_string();
    for flags in [vec!["--allow-write", &out_arg], vec!["--allow-all"]] {
        let mut args = vec!["run", &writer, "--device", "cpu", "--run-dir", &run_arg];
        args.extend(flags.iter().copied());
        let out = drive(&args);
        assert!(out.status.success(), "{flags:?}: {}", text(&out.stderr));
    }
    assert!(outside.join("w.png").exists());

    // The REPL has the same model.
    let mut child = Command::new(env!("CARGO_BIN_EXE_drive"))
        .args(["repl", "--run-dir", &run_arg])
        .current_dir(dir.join("scripts"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(
        child.stdin.as_mut().unwrap(),
        format!("read_metrics(\"{o}/metrics.jsonl\")\n").as_bytes(),
    )
    .unwrap();
    let out = child.wait_with_output().unwrap();
    let all = format!("{}{}", text(&out.stdout), text(&out.stderr));
    assert!(
        all.contains("read_metrics: reading") && all.contains("--allow-read"),
        "{all}"
    );
}
