//! `drive repl` driven through piped stdin.

mod child;

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

struct Session {
    stdout: String,
    stderr: String,
    code: Option<i32>,
}

fn repl(input: &str, args: &[&str], env: &[(&str, &str)]) -> Session {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_drive"));
    cmd.arg("repl")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("RUST_LOG")
        .env("DRIVE_HISTORY", "")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().expect("start drive repl");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    Session {
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        code: out.status.code(),
    }
}

fn scratch(name: &str) -> PathBuf {
    child::scratch("repl", name)
}

#[test]
fn scope_persists_multiline_input_continues_and_errors_do_not_end_it() {
    let s = repl(
        "let x = 20;\n\
         fn twice(v) {\n\
             v * 2\n\
         }\n\
         twice(x) + 2\n\
         undefined_thing + 1\n\
         zeros([2]) + ones([3])\n\
         let t = tensor([[1.0, 2.0],\n\
                         [3.0, 4.0]]);\n\
         t.sum()\n\
         :type t\n\
         :type x * 1.5\n\
         print(`x is ${x}`);\n\
         x\n\
         :quit\n\
         print(\"not reached\");\n",
        &[],
        &[],
    );
    assert_eq!(s.code, Some(0), "{}", s.stderr);
    assert_eq!(
        s.stdout,
        "=> 42\n\
         => tensor(10.0, shape=[], dtype=float32)\n\
         Tensor [2, 2] float32 cpu\n\
         f64\n\
         x is 20\n\
         => 20\n"
    );
    assert!(
        s.stderr.contains("Undefined variable: undefined_thing"),
        "{}",
        s.stderr
    );
    assert!(s.stderr.contains("--> <repl:4>:1:1"), "{}", s.stderr);
    assert!(s.stderr.contains("Tensor.add"), "{}", s.stderr);
}

#[test]
fn load_script_and_imports_persist() {
    let dir = scratch("load");
    let helper = dir.join("helper.rhai");
    std::fs::write(&helper, "fn inc(x) { x + 1 }\nlet loaded = 5;\n").unwrap();
    let helper = helper.display().to_string();
    // `:load` reads only what the session may: the scratch folder is allowed.
    let allowed = dir.display().to_string();
    let s = repl(
        &format!(
            ":load {helper}\ninc(loaded)\nimport \"util\" as u;\nu::mean([2.0, 4.0])\n:load {allowed}/no-such-file.rhai\n1 + 1\n"
        ),
        &["--allow-read", &allowed],
        &[],
    );
    assert_eq!(
        s.stdout,
        format!("loaded {helper}\n=> 6\n=> 3.0\n=> 2\n"),
        "{}",
        s.stderr
    );
    assert!(
        s.stderr
            .contains(&format!("cannot read script {allowed}/no-such-file.rhai: ")),
        "{}",
        s.stderr
    );

    let s = repl("inc(loaded) * 10\n", &["--script", &helper], &[]);
    assert_eq!(s.stdout, "=> 60\n", "{}", s.stderr);
}

#[test]
fn settings_reach_the_session() {
    let s = repl(
        "k * 2\nsetting(\"lr\", 0.5)\n",
        &["--set", "k=3", "--set", "lr=0.25"],
        &[],
    );
    assert_eq!(s.stdout, "=> 6\n=> 0.25\n", "{}", s.stderr);
}

#[test]
fn help_and_unknown_commands() {
    let s = repl(
        ":help\n:help sigmoid\n:frobnicate\n:vars\nlet a = 1;\n:vars\n",
        &[],
        &[],
    );
    assert!(s.stdout.contains(":type EXPR"), "{}", s.stdout);
    assert!(s.stdout.contains("### `sigmoid`"), "{}", s.stdout);
    assert!(s.stdout.contains("(no variables)"), "{}", s.stdout);
    assert!(s.stdout.contains("let a: i64"), "{}", s.stdout);
    assert!(
        s.stderr.contains("unknown command `:frobnicate`"),
        "{}",
        s.stderr
    );
}

#[test]
fn unfinished_input_at_the_end_is_reported() {
    let s = repl("1 + 1\nfn f(x) {\n  x\n", &[], &[]);
    assert_eq!(s.code, Some(0));
    assert_eq!(s.stdout, "=> 2\n");
    assert!(s.stderr.contains("syntax error"), "{}", s.stderr);
}

#[test]
fn history_is_written_when_asked_for() {
    let dir = scratch("history");
    let file = dir.join("history");
    let s = repl(
        "let a = 1;\nfn g(x) {\n  x\n}\na + 1\n",
        &[],
        &[("DRIVE_HISTORY", file.to_str().unwrap())],
    );
    assert_eq!(s.stdout, "=> 2\n", "{}", s.stderr);
    let history = std::fs::read_to_string(&file).expect("history file written");
    assert!(history.contains("let a = 1;"), "{history}");
    assert!(history.contains("a + 1"), "{history}");
    assert!(history.contains("fn g(x) {"), "{history}");
}

#[test]
fn ctrl_c_stops_the_running_input_but_not_the_session() {
    use std::io::{BufRead, BufReader};
    let mut child = Command::new(env!("CARGO_BIN_EXE_drive"))
        .arg("repl")
        .env_remove("RUST_LOG")
        .env("DRIVE_HISTORY", "")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"print(\"go\");\nloop { }\n").unwrap();
    stdin.flush().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    assert_eq!(first, "go\n");
    std::thread::sleep(std::time::Duration::from_millis(200));
    child::send_signal(&child, "-INT");
    // Twice more later: each input starts with a fresh interrupt count.
    stdin.write_all(b"1 + 1\nloop { }\n").unwrap();
    stdin.flush().unwrap();
    let mut second = String::new();
    stdout.read_line(&mut second).unwrap();
    assert_eq!(second, "=> 2\n");
    std::thread::sleep(std::time::Duration::from_millis(200));
    child::send_signal(&child, "-INT");
    stdin.write_all(b"3 * 3\n").unwrap();
    drop(stdin);
    let (code, rest, stderr) = child::finish(&mut child, &mut stdout);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(rest, "=> 9\n", "{stderr}");
    assert_eq!(
        stderr.matches("interrupted (Ctrl-C / SIGTERM)").count(),
        2,
        "{stderr}"
    );
}
