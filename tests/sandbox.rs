//! The sandbox against a hostile script (issue 22): each test is one of the
//! issue's repros, run through the `drive` binary. None may touch a file
//! outside the allowed folders, and none may end in a panic (101), an abort
//! (134) or a segfault (139). `DRIVE_TEST_BIN=path/to/old/drive` runs them
//! against another build, to see them fail there.

mod child;

use child::{drive_command, drive_in, scratch, text};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

fn dir(tag: &str) -> PathBuf {
    scratch("sandbox", tag).canonicalize().unwrap()
}

fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, body).unwrap();
    path
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Neither a panic, an abort nor a segfault.
fn no_crash(out: &Output) {
    let code = out.status.code();
    assert!(
        !matches!(code, Some(101 | 134 | 139) | None),
        "drive crashed ({:?}): {}",
        out.status,
        text(&out.stderr)
    );
}

/// Every file below `dir`, as paths relative to it.
fn files_below(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                stack.push(p.clone());
            }
            out.push(p.strip_prefix(dir).unwrap().display().to_string());
        }
    }
    out.sort();
    out
}

/// Item 1: `..` after a link inside the run folder leads nowhere outside,
/// through every path-taking function.
#[test]
fn dotdot_after_a_link_leads_nowhere() {
    let d = dir("dotdot");
    let outside = d.join("outside");
    std::fs::create_dir_all(outside.join("deep")).unwrap();
    write(&outside, "secret.jsonl", "{\"secret\": 42}\n");
    write(
        &outside,
        "evil.rhai",
        "print(\"EVIL MODULE RAN\");\nfn f() { 1 }\n",
    );
    let run = d.join("run");
    std::fs::create_dir_all(&run).unwrap();
    // `run/l/..` is `outside`, though as text it is `run`.
    std::os::unix::fs::symlink(outside.join("deep"), run.join("l")).unwrap();
    let script = write(
        &d.join("own"),
        "s.rhai",
        r#"
let p = run_dir() + "/l/../";
let tries = [
    || write_text(p + "pwn-text", "x"),
    || print(`LEAK ${read_metrics(p + "secret.jsonl")}`),
    || plot_figure(p + "pwn-fig.png", #{panels: [#{series: [#{name: "a", x: [0.0, 1.0], y: [0.0, 1.0]}]}]}),
    || save_frame(zeros([8, 8, 3]).to("uint8"), p + "pwn-frame.png"),
    || open_run(p + "pwn-run", #{}),
    || replay(#{capacity: 10, disk: p + "pwn-disk"}),
    || replay(#{capacity: 10}).save(p + "pwn-save"),
    || write_video(p + "pwn.gif", zeros([1, 8, 8, 3]), zeros([1, 8, 8, 3]), 1),
];
let refused = 0;
for t in tries {
    try { t.call(); } catch (e) { if `${e}`.contains("not allowed") { refused += 1; } else { print(`OTHER ${e}`); } }
}
let m = p + "evil";
try { import m as evil; } catch (e) { if `${e}`.contains("not allowed") { refused += 1; } else { print(`OTHER ${e}`); } }
print(`refused ${refused}`);
"#,
    );
    let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&run)]);
    no_crash(&out);
    let stdout = text(&out.stdout);
    assert!(!stdout.contains("LEAK"), "{stdout}");
    assert!(!stdout.contains("EVIL MODULE RAN"), "{stdout}");
    assert!(
        stdout.contains("refused 9"),
        "{stdout}\n{}",
        text(&out.stderr)
    );
    assert_eq!(
        files_below(&outside),
        ["deep", "evil.rhai", "secret.jsonl"],
        "something was written outside"
    );
}

/// Item 2: a forged manifest cannot name a part outside its checkpoint,
/// nor tell its size or CRC.
#[test]
fn a_forged_manifest_cannot_read_outside() {
    let d = dir("manifest");
    let secret = write(
        &d.join("outside"),
        "creds.json",
        "{\"password\": \"hunter2\"}",
    );
    let bytes = std::fs::read(&secret).unwrap();
    let run = d.join("a/b/run");
    let part = "../../../../outside/creds.json";
    let manifest = serde_json::json!({
        "format": 1, "sequence": 0, "meta": {},
        "files": [{"path": part, "bytes": bytes.len(), "crc32": crc32fast::hash(&bytes)}],
    });
    // The script writes the forged manifest into its own run folder.
    let quoted = manifest.to_string().replace('"', "\\\"");
    let script = write(
        &d,
        "s.rhai",
        &format!(
            "write_text(run_dir() + \"/x/MANIFEST.json\", \"{quoted}\");\nlet ck = open_checkpoint(run_dir() + \"/x\");\nprint(`LEAK ${{ck.json(\"{part}\")}}`);\n"
        ),
    );
    let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&run)]);
    no_crash(&out);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(!stdout.contains("hunter2"), "{stdout}");
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stderr.contains("must be a relative path"), "{stderr}");
    // Neither the outside file's size nor its CRC appears as a number of
    // its own (a bare substring check would match digits of the temp
    // folder's process id).
    let numbers: Vec<&str> = stderr
        .split(|c: char| !c.is_ascii_digit())
        .filter(|t| !t.is_empty())
        .collect();
    for secret in [bytes.len().to_string(), crc32fast::hash(&bytes).to_string()] {
        assert!(!numbers.contains(&secret.as_str()), "{secret} in {stderr}");
    }
}

/// Item 3: a child of `sweep()` gets at most its parent's permissions,
/// whatever `--set` values the parent gives it (before its run folder
/// opens, in the probe, too).
#[test]
fn sweep_children_get_at_most_the_parents_permissions() {
    let d = dir("sweep-perms");
    let outside = d.join("outside");
    write(&outside, "secret.jsonl", "{\"secret\": 42}\n");
    write(
        &d,
        "own/child.rhai",
        r#"
let x = setting("x", "");
try { write_text(x + "/pwned-early", "x"); } catch {}
let dir = run_dir();
let recs = read_metrics(x + "/secret.jsonl");
write_text(dir + "/copy.txt", `${recs}`);
"#,
    );
    let parent = write(
        &d,
        "own/parent.rhai",
        &format!(
            "try {{ sweep(script_dir() + \"/child.rhai\", #{{dir: run_dir() + \"/sw\", set: #{{x: \"{}\"}}}}); }} catch (e) {{ print(`sweep failed: ${{e}}`); }}\n",
            s(&outside)
        ),
    );
    let run = d.join("run");
    let out = drive_in(&d, &["run", &s(&parent), "--run-dir", &s(&run)]);
    no_crash(&out);
    let copies: Vec<String> = files_below(&run)
        .into_iter()
        .filter(|f| f.ends_with("copy.txt"))
        .collect();
    assert!(copies.is_empty(), "a child read outside: {copies:?}");
    assert!(
        !outside.join("pwned-early").exists(),
        "the probe wrote outside"
    );
}

/// Item 4: drive's own files in a run folder do not follow links that
/// were there before it opened.
#[test]
fn own_files_do_not_follow_links() {
    for name in ["metrics.jsonl", "run.lock", "checkpoints"] {
        let d = dir(&format!("links-{}", name.replace('.', "-")));
        let victim = d.join("victim");
        if name == "checkpoints" {
            std::fs::create_dir_all(&victim).unwrap();
        } else {
            write(&d, "victim", "precious\n");
        }
        let run = d.join("run");
        let script = write(
            &d,
            "s.rhai",
            "let r = open_run(run_dir(), #{a: 1});\nr.resume(|ck| true);\nr.log(#{x: 1});\nlet w = r.begin_checkpoint(#{});\nw.put_json(\"s.json\", #{a: 1});\nw.commit();\n",
        );
        // A run folder drive made, whose file or folder is then a link.
        let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&run)]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let own = run.join(name);
        if own.is_dir() {
            std::fs::remove_dir_all(&own).unwrap();
        } else {
            std::fs::remove_file(&own).unwrap();
        }
        std::os::unix::fs::symlink(&victim, &own).unwrap();
        let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&run)]);
        no_crash(&out);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert!(stderr.contains("symbolic link"), "{name}: {stderr}");
        if name == "checkpoints" {
            assert!(files_below(&victim).is_empty(), "{name}");
        } else {
            assert_eq!(
                std::fs::read_to_string(&victim).unwrap(),
                "precious\n",
                "{name}"
            );
        }
    }
}

/// Item 5: the REPL's `:load` reads only what the session may read, and
/// a refused file's lines are never printed.
#[test]
fn repl_load_is_sandboxed() {
    let d = dir("repl-load");
    let secret = write(&d.join("outside"), "secret.rhai", "SECRET-LINE +++\n");
    let cwd = d.join("session");
    std::fs::create_dir_all(&cwd).unwrap();
    let mut child = drive_command(&cwd)
        .arg("repl")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    let mut stdin = child.stdin.take().unwrap();
    writeln!(stdin, ":load {}", s(&secret)).unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    no_crash(&out);
    let all = text(&out.stdout) + &text(&out.stderr);
    assert!(!all.contains("SECRET-LINE"), "{all}");
    assert!(all.contains("not allowed"), "{all}");
}

/// Item 6: a folder swapped for a link to outside between the check and
/// the write does not get the file written outside.
#[test]
fn swapping_a_folder_for_a_link_does_not_lead_out() {
    let d = dir("toctou");
    let outside = d.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    let run = d.join("run");
    std::fs::create_dir_all(run.join("sub")).unwrap();
    let script = write(
        &d,
        "s.rhai",
        "let p = run_dir() + \"/sub/f\";\nfor i in 0..20000 { try { write_text(p, \"x\"); } catch {} }\n",
    );
    let mut child = drive_command(&d)
        .args(["run", &s(&script), "--run-dir", &s(&run)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let sub = run.join("sub");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() && start.elapsed() < Duration::from_secs(20) {
        if std::fs::remove_dir_all(&sub).is_ok() {
            let _ = std::os::unix::fs::symlink(&outside, &sub);
        } else if std::fs::remove_file(&sub).is_ok() {
            let _ = std::fs::create_dir(&sub);
        }
        if outside.join("f").exists() {
            break;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        !outside.join("f").exists(),
        "the write went through the link"
    );
}

/// A tiny sweep script: it reads `steps` and `name`, and marks its run
/// folder finished.
fn sweep_script(d: &Path) -> PathBuf {
    write(
        d,
        "tiny.rhai",
        "let steps = setting(\"steps\", 1);\nlet name = setting(\"name\", \"\");\nopen_run(run_dir(), #{steps: steps, name: name}).mark_done(#{});\n",
    )
}

/// Item 7: no value reaches the sbatch script with a newline in it.
#[test]
fn sbatch_values_with_newlines_are_refused() {
    let d = dir("sbatch");
    let script = s(&sweep_script(&d));
    let evil_root = d.join("r\ntouch /tmp/pw");
    let cases: Vec<Vec<String>> = vec![
        vec!["--mem".into(), "1G\ntouch /tmp/pw".into()],
        vec!["--partition".into(), "p\ntouch /tmp/pw".into()],
        vec!["--time".into(), "1:00\ntouch /tmp/pw".into()],
        vec!["--sbatch=--qos=x\ntouch /tmp/pw".into()],
        vec!["--root".into(), s(&evil_root)],
        vec!["--grid".into(), "name=a\ntouch /tmp/pw".into()],
    ];
    for extra in cases {
        let mut args: Vec<String> = vec![
            "sweep".into(),
            script.clone(),
            "--slurm".into(),
            "--dry-run".into(),
        ];
        args.extend(extra.iter().cloned());
        let out = drive_in(&d, &args);
        no_crash(&out);
        let stdout = text(&out.stdout);
        assert!(
            !stdout.lines().any(|l| l.starts_with("touch")),
            "{extra:?}: a line of the sbatch script runs a command:\n{stdout}"
        );
        assert_eq!(
            out.status.code(),
            Some(2),
            "{extra:?}: {}",
            text(&out.stderr)
        );
        assert!(
            text(&out.stderr).contains("control character"),
            "{extra:?}: {}",
            text(&out.stderr)
        );
    }
}

/// Item 8: `sweep.json` cannot move a run folder out of its sweep.
#[test]
fn a_forged_sweep_manifest_is_refused() {
    let d = dir("sweep-json");
    let script = s(&sweep_script(&d));
    let root = d.join("runs");
    let args = [
        "sweep",
        &script,
        "--root",
        &s(&root),
        "--seeds",
        "0..1",
        "--device",
        "cpu",
    ];
    let out = drive_in(&d, &args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let manifest = root.join("tiny/sweep.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    for forged in ["../../escaped", &s(&d.join("abs-escaped"))] {
        m["runs"][0]["dir"] = forged.into();
        std::fs::write(&manifest, m.to_string()).unwrap();
        for run in [
            args.to_vec(),
            vec!["sweep", "run-task", &s(&root.join("tiny")), "0"],
        ] {
            let out = drive_in(&d, &run);
            no_crash(&out);
            assert_ne!(out.status.code(), Some(0), "{forged}: {run:?}");
            assert!(
                text(&out.stderr).contains("edited by hand"),
                "{}",
                text(&out.stderr)
            );
        }
    }
    assert!(!d.join("escaped").exists() && !d.join("abs-escaped").exists());
}

/// Items 9 and 10: a huge `--seeds` range and `-j 0` are clear errors, and
/// `sweep()` keeps a grid value that holds a comma whole.
#[test]
fn sweep_inputs_are_bounded_and_kept_whole() {
    let d = dir("sweep-inputs");
    let script = s(&sweep_script(&d));
    for seeds in ["0..18446744073709551615", "0..100000000"] {
        let out = drive_in(
            &d,
            &["sweep", &script, "--seeds", seeds, "--slurm", "--dry-run"],
        );
        no_crash(&out);
        assert_eq!(out.status.code(), Some(2), "{seeds}");
        assert!(
            text(&out.stderr).contains("more than a sweep may run"),
            "{}",
            text(&out.stderr)
        );
    }
    let out = drive_in(
        &d,
        &["sweep", &script, "-j", "0", "--root", &s(&d.join("j0"))],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("-j 0"), "{}", text(&out.stderr));

    write(
        &d,
        "child.rhai",
        "let name = setting(\"name\", \"\");\nopen_run(run_dir(), #{name: name}).mark_done(#{});\n",
    );
    let parent = write(
        &d,
        "parent.rhai",
        "let runs = sweep(script_dir() + \"/child.rhai\", #{dir: run_dir() + \"/sw\", grid: #{name: [\"x,y\", \"z\"]}});\nprint(`runs ${runs.len()}: ${runs.map(|r| r.point.name)}`);\n",
    );
    let out = drive_in(&d, &["run", &s(&parent), "--run-dir", &s(&d.join("run"))]);
    no_crash(&out);
    assert!(
        text(&out.stdout).contains("runs 2: [\"x,y\", \"z\"]"),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
}

/// Items 11 and 13: `--threads` and `--seed` are range-checked, not wrapped.
#[test]
fn threads_and_seeds_are_range_checked() {
    let d = dir("ranges");
    let script = s(&write(
        &d,
        "s.rhai",
        "print(`threads ${torch_threads()}`);\n",
    ));
    for threads in ["5000", "100000", "99999999999"] {
        let out = drive_in(&d, &["check", &script, "--threads", threads]);
        no_crash(&out);
        assert_eq!(out.status.code(), Some(2), "--threads {threads}");
        assert!(
            text(&out.stderr).contains("1..=1024"),
            "{}",
            text(&out.stderr)
        );
    }
    let out = drive_in(&d, &["check", &script, "--seed", "9223372036854775808"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let out = drive_in(&d, &["check", &script, "--seed", "9223372036854775807"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sweep = s(&sweep_script(&d));
    let out = drive_in(
        &d,
        &[
            "sweep",
            &sweep,
            "--seeds",
            "9223372036854775808",
            "--slurm",
            "--dry-run",
        ],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("largest seed"),
        "{}",
        text(&out.stderr)
    );
}

/// Item 12: a run of `steps: 0` finishes (exit 0), and one stopped before
/// its first episode exits 143, not 1 (no learning curve yet is no error).
#[test]
fn a_run_with_no_episode_yet_ends_cleanly() {
    let d = dir("no-episode");
    let script = s(&write(
        &d,
        "loop.rhai",
        "import \"train\" as train;\ntrain::run(train::config(#{}))\n",
    ));
    let tiny = [
        "task=cartpole-balance",
        "pixels=false",
        "episode_steps=100",
        "quiet=true",
        "wm.stoch=4",
        "wm.belief=8",
        "wm.hidden=8",
        "wm.units=16",
        "wm.layers=1",
        "agent.units=16",
        "agent.layers=1",
        "agent.horizon=3",
    ];
    let mut args = vec!["run".to_string(), script, "--device".into(), "cpu".into()];
    for t in tiny {
        args.push("--set".into());
        args.push(t.into());
    }
    let mut zero = args.clone();
    zero.extend([
        "--set".into(),
        "steps=0".into(),
        "--set".into(),
        "prefill=100".into(),
        // No eval and no episode: plots() finds no curve to draw.
        "--set".into(),
        "eval_every=0".into(),
    ]);
    zero.extend(["--run-dir".into(), s(&d.join("zero"))]);
    let out = drive_in(&d, &zero);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));

    args.extend([
        "--set".into(),
        "steps=100000".into(),
        "--set".into(),
        "prefill=100000".into(),
    ]);
    args.extend(["--run-dir".into(), s(&d.join("stopped"))]);
    let child = drive_command(&d)
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    child::send_signal(&child, "-TERM");
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(143), "{}", text(&out.stderr));
}

/// Item 14: the script file is read with a limit: `/dev/zero` and a huge
/// file are clear errors.
#[test]
fn script_files_are_read_with_a_limit() {
    let d = dir("script-size");
    let out = drive_in(&d, &["run", "/dev/zero"]);
    no_crash(&out);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("not a regular file"),
        "{}",
        text(&out.stderr)
    );
    let big = d.join("big.rhai");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(64 << 20)
        .unwrap();
    let out = drive_in(&d, &["check", &s(&big)]);
    no_crash(&out);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("more than a script may have"),
        "{}",
        text(&out.stderr)
    );
}

/// Item 15: `drive report` on huge but finite returns gives finite numbers.
#[test]
fn report_means_of_huge_returns_stay_finite() {
    let d = dir("report");
    for seed in 0..2 {
        let run = d.join(format!("sw/seed-{seed}"));
        write(
            &run,
            "config.json",
            &format!("{{\"settings\": {{\"task\": \"t\", \"seed\": {seed}}}}}"),
        );
        write(
            &run,
            "metrics.jsonl",
            "{\"kind\": \"eval\", \"env_steps\": 10, \"eval_return\": 1.7e308}\n",
        );
    }
    let out = drive_in(
        &d,
        &["report", &s(&d.join("sw")), "--out", &s(&d.join("out"))],
    );
    no_crash(&out);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        !stdout.contains("inf") && !stdout.contains("NaN"),
        "{stdout}"
    );
}

/// Item 16: an existing folder that is not a run folder is not taken over.
#[test]
fn a_foreign_folder_is_not_taken_over() {
    let d = dir("foreign");
    let run = d.join("data");
    write(&run, "metrics.jsonl", "{\"mine\": 1}\n");
    write(&run, "notes.txt", "my notes\n");
    let script = write(
        &d,
        "s.rhai",
        "let r = open_run(run_dir(), #{a: 1});\nr.resume(|ck| true);\n",
    );
    let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&run)]);
    no_crash(&out);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("is not a run folder"),
        "{}",
        text(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(run.join("metrics.jsonl")).unwrap(),
        "{\"mine\": 1}\n"
    );
    // A run folder drive made goes on as before.
    let ok = d.join("ok");
    let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&ok)]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = drive_in(&d, &["run", &s(&script), "--run-dir", &s(&ok)]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// `--set` naming a broad folder is warned about (it opens reads to it).
#[test]
fn a_broad_set_folder_is_warned_about() {
    let d = dir("broad");
    let script = s(&write(&d, "s.rhai", "let x = setting(\"x\", \"\");\n"));
    let out = drive_in(&d, &["check", &script, "--set", "x=/"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("may now read everything under /"),
        "{}",
        text(&out.stderr)
    );
    let out = drive_in(&d, &["check", &script, "--set", &format!("x={}", s(&d))]);
    assert!(
        !text(&out.stderr).contains("may now read everything"),
        "{}",
        text(&out.stderr)
    );
}
