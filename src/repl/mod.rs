//! `drive repl`: an interactive session on the shared runtime.
//!
//! Variables, functions and imports persist across inputs. An input that
//! does not parse yet because it is unfinished (an open brace, bracket or
//! string) continues on the next line. Errors are reported and the session
//! goes on. On a terminal it is a rustyline editor with history
//! (`$DRIVE_HISTORY`, default `~/.local/state/drive/history`) and tab
//! completion of registered functions and methods; with piped stdin it
//! reads lines without prompts and prints results, so it can be scripted
//! and tested.
//!
//! Commands: `:help [NAME]`, `:type EXPR`, `:load FILE`, `:vars`, `:quit`.

use crate::runtime::{Runtime, RuntimeOptions, ScriptError};
use crate::script::tensor::Tensor;
use rhai::{Dynamic, ParseErrorType, Scope, AST};
use rustyline::completion::{Completer, Pair};
use rustyline::history::{DefaultHistory, History};
use rustyline::{Helper, Highlighter, Hinter, Validator};
use std::collections::BTreeSet;
use std::io::{BufRead, IsTerminal};
use std::path::{Path, PathBuf};

const HELP: &str = "\
drive repl: Rhai with drive's script API (the full list: `drive doc`).
Variables, functions and imports persist; unfinished input continues on the next line.
  :help [NAME]   this help, or the docs of functions whose name contains NAME
  :type EXPR     the type of EXPR's value (shape and dtype for tensors)
  :load FILE     run FILE in this session (its variables and functions stay)
  :vars          the variables defined so far
  :quit          leave (also Ctrl-D); Ctrl-C cancels the current input";

const KEYWORDS: &[&str] = &[
    "let", "const", "fn", "if", "else", "while", "loop", "for", "in", "return", "break",
    "continue", "import", "as", "true", "false", "throw", "try", "catch", "switch", "print",
    "debug", "type_of", "private", "this", "global",
];

const COMMANDS: &[&str] = &[":help", ":type", ":load", ":vars", ":quit"];

/// Runs a session; `script` is loaded first. Returns the exit status.
/// `options` is called on the session's thread (runtime options are not `Send`).
pub fn run<F>(options: F, script: Option<PathBuf>) -> anyhow::Result<i32>
where
    F: FnOnce() -> anyhow::Result<RuntimeOptions> + Send + 'static,
{
    Ok(crate::runtime::with_large_stack(move || {
        let options = match options() {
            Ok(options) => options,
            Err(e) => {
                eprintln!("error: {e:#}");
                return 2;
            }
        };
        let session = std::panic::AssertUnwindSafe(move || {
            let mut session = Session::new(Runtime::new(options));
            if let Some(path) = script {
                match session.load(&path) {
                    Ok(()) => {}
                    Err(e) => eprintln!("{e}"),
                }
            }
            if std::io::stdin().is_terminal() {
                interactive(&mut session)
            } else {
                piped(&mut session, std::io::stdin().lock())
            }
        });
        match std::panic::catch_unwind(session) {
            Ok(Ok(())) => 0,
            Ok(Err(e)) => {
                eprintln!("drive repl: {e:#}");
                1
            }
            Err(panic) => {
                eprintln!("error: {}", crate::runtime::internal_error(&panic));
                crate::runtime::EXIT_INTERNAL_ERROR
            }
        }
    }))
}

/// What one input produced.
#[derive(Debug, PartialEq)]
pub enum Reply {
    /// Print this on stdout.
    Out(String),
    /// Print this on stderr; the session goes on.
    Err(String),
    /// Nothing to show.
    Quiet,
    /// End the session.
    Quit,
}

/// The state kept across inputs: scope, script functions, imports (in the
/// runtime's engine) and a counter naming inputs `<repl:N>` in errors.
pub struct Session {
    rt: Runtime,
    scope: Scope<'static>,
    functions: AST,
    inputs: usize,
}

impl Session {
    /// A session whose scope starts with the `--set` constants.
    pub fn new(rt: Runtime) -> Self {
        let scope = rt.settings_scope();
        Session {
            rt,
            scope,
            functions: AST::empty(),
            inputs: 0,
        }
    }

    /// Whether `text` is unfinished (so the next line continues it).
    pub fn is_incomplete(&self, text: &str) -> bool {
        if text.trim_start().starts_with(':') {
            return false;
        }
        let Err(err) = self.rt.engine().compile_with_scope(&self.scope, text) else {
            return false;
        };
        match err.err_type() {
            ParseErrorType::UnexpectedEOF => true,
            ParseErrorType::BadInput(rhai::LexError::UnterminatedString) => true,
            _ => unclosed(text),
        }
    }

    /// Handles one complete input: a `:command` or script text.
    pub fn handle(&mut self, input: &str) -> Reply {
        let trimmed = input.trim();
        if trimmed.is_empty() {
            return Reply::Quiet;
        }
        if let Some(command) = trimmed.strip_prefix(':') {
            return self.command(command);
        }
        match self.eval(input) {
            Ok(value) if value.is_unit() => Reply::Quiet,
            Ok(value) => Reply::Out(format!("=> {}", self.show(&value))),
            Err(e) => Reply::Err(e.to_string()),
        }
    }

    fn command(&mut self, command: &str) -> Reply {
        let (name, arg) = command
            .split_once(char::is_whitespace)
            .map(|(n, a)| (n, a.trim()))
            .unwrap_or((command, ""));
        match name {
            "q" | "quit" | "exit" => Reply::Quit,
            "h" | "help" if arg.is_empty() => Reply::Out(HELP.to_string()),
            "h" | "help" => {
                let docs = crate::script::docs::markdown(self.rt.engine(), Some(arg));
                if docs.contains("\n### ") {
                    Reply::Out(docs)
                } else {
                    Reply::Err(format!(
                        "no function or type named like `{arg}` (see `drive doc`)"
                    ))
                }
            }
            "t" | "type" if arg.is_empty() => Reply::Err("usage: :type EXPR".into()),
            "t" | "type" => match self.type_of(arg) {
                Ok(text) => Reply::Out(text),
                Err(e) => Reply::Err(e.to_string()),
            },
            "l" | "load" if arg.is_empty() => Reply::Err("usage: :load FILE".into()),
            "l" | "load" => match self.load(Path::new(arg)) {
                Ok(()) => Reply::Out(format!("loaded {arg}")),
                Err(e) => Reply::Err(e.to_string()),
            },
            "vars" => {
                let vars: Vec<String> = self
                    .scope
                    .iter_raw()
                    .map(|(name, constant, value)| {
                        let kind = if constant { "const" } else { "let" };
                        format!("{kind} {name}: {}", self.type_name(value))
                    })
                    .collect();
                if vars.is_empty() {
                    Reply::Out("(no variables)".into())
                } else {
                    Reply::Out(vars.join("\n"))
                }
            }
            other => Reply::Err(format!("unknown command `:{other}` (see :help)")),
        }
    }

    /// Compiles and runs `text` in the session's scope; functions it defines
    /// and modules it imports stay for later inputs.
    pub fn eval(&mut self, text: &str) -> Result<Dynamic, ScriptError> {
        self.inputs += 1;
        let name = format!("<repl:{}>", self.inputs);
        self.eval_named(&name, text)
    }

    fn eval_named(&mut self, name: &str, text: &str) -> Result<Dynamic, ScriptError> {
        // A signal that came while waiting for input must not stop this one.
        crate::interrupts::reset_interrupt();
        let ast = self.rt.compile_source(name, text, &self.scope)?;
        let mut merged = self.functions.merge(&ast);
        merged.set_source(name);
        let result = self.rt.eval_ast(&mut self.scope, &merged);
        crate::interrupts::reset_interrupt();
        self.functions = merged.clone_functions_only();
        let value = result?;
        self.rt.keep_imports(&ast)?;
        Ok(value)
    }

    /// Runs a script file in the session (`:load`, `--script`).
    pub fn load(&mut self, path: &Path) -> Result<(), ScriptError> {
        let text = crate::runtime::read_allowed_script(":load", path)?;
        self.eval_named(&path.display().to_string(), &text)
            .map(|_| ())
    }

    /// `:type EXPR`: evaluates `expr` on a copy of the scope.
    fn type_of(&mut self, expr: &str) -> Result<String, ScriptError> {
        let ast = self.rt.compile_source("<repl:type>", expr, &self.scope)?;
        let merged = self.functions.merge(&ast);
        let mut scope = self.scope.clone();
        let result = self.rt.eval_ast(&mut scope, &merged);
        crate::interrupts::reset_interrupt();
        Ok(self.type_name(&result?))
    }

    /// A value's script type, with shape, dtype and device for tensors.
    fn type_name(&self, value: &Dynamic) -> String {
        if let Some(t) = value.read_lock::<Tensor>() {
            return format!(
                "Tensor {:?} {} {}",
                t.0.size(),
                crate::script::tensor::dtype_name(t.0.kind()),
                crate::device::device_name(t.0.device())
            );
        }
        let name = self
            .rt
            .engine()
            .map_type_name(value.type_name())
            .to_string();
        if let Some(items) = value.read_lock::<rhai::Array>() {
            return format!("{name} ({} items)", items.len());
        }
        if let Some(map) = value.read_lock::<rhai::Map>() {
            return format!("{name} ({} keys)", map.len());
        }
        name
    }

    /// A value as `to_debug` renders it (tensors summarised, strings quoted).
    fn show(&self, value: &Dynamic) -> String {
        let mut scope = Scope::new();
        scope.push_dynamic("value", value.clone());
        self.rt
            .engine()
            .eval_with_scope::<String>(&mut scope, "to_debug(value)")
            .unwrap_or_else(|_| format!("{value:?}"))
    }

    /// Words for tab completion: registered functions and properties,
    /// keywords, and the variables defined so far.
    pub fn completions(&self) -> Vec<String> {
        let mut words: BTreeSet<String> = self
            .rt
            .function_names()
            .into_iter()
            .map(|n| {
                n.trim_start_matches("get$")
                    .trim_start_matches("set$")
                    .to_string()
            })
            .filter(|n| n.starts_with(|c: char| c.is_alphabetic() || c == '_') && !n.contains('$'))
            .collect();
        words.extend(KEYWORDS.iter().map(|k| k.to_string()));
        words.extend(self.scope.iter_raw().map(|(name, ..)| name.to_string()));
        words.into_iter().collect()
    }
}

/// Whether brackets, braces or a block comment are left open (strings and
/// comments are skipped).
fn unclosed(text: &str) -> bool {
    let mut depth = 0i64;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => depth -= 1,
            '"' | '`' | '\'' => {
                let mut closed = false;
                while let Some(d) = chars.next() {
                    if d == '\\' {
                        chars.next();
                    } else if d == c {
                        closed = true;
                        break;
                    }
                }
                if !closed {
                    return true;
                }
            }
            '/' if chars.peek() == Some(&'/') => {
                for d in chars.by_ref() {
                    if d == '\n' {
                        break;
                    }
                }
            }
            '/' if chars.peek() == Some(&'*') => {
                chars.next();
                let mut closed = false;
                let mut prev = ' ';
                for d in chars.by_ref() {
                    if prev == '*' && d == '/' {
                        closed = true;
                        break;
                    }
                    prev = d;
                }
                if !closed {
                    return true;
                }
            }
            _ => {}
        }
    }
    depth > 0
}

/// Completion candidates for the word ending at `pos` in `line`: returns
/// where the word starts and the words (from `words`, sorted) it can become.
pub fn complete_word(words: &[String], line: &str, pos: usize) -> (usize, Vec<String>) {
    let head = &line[..pos];
    let start = head
        .char_indices()
        .rev()
        .find(|(_, c)| !(c.is_alphanumeric() || *c == '_' || *c == ':'))
        .map(|(i, c)| i + c.len_utf8())
        .unwrap_or(0);
    let prefix = &head[start..];
    if let Some(command) = prefix.strip_prefix(':') {
        if start == 0 {
            let found = COMMANDS
                .iter()
                .filter(|c| c[1..].starts_with(command))
                .map(|c| c.to_string())
                .collect();
            return (0, found);
        }
    }
    // `module::name` and plain words complete on the last segment.
    let start = start + prefix.rfind(':').map(|i| i + 1).unwrap_or(0);
    let prefix = &line[start..pos];
    if prefix.is_empty() {
        return (pos, Vec::new());
    }
    let found = words
        .iter()
        .filter(|w| w.starts_with(prefix))
        .cloned()
        .collect();
    (start, found)
}

#[derive(Helper, Hinter, Highlighter, Validator)]
struct ReplHelper {
    words: Vec<String>,
}

impl Completer for ReplHelper {
    type Candidate = Pair;

    fn complete(
        &self,
        line: &str,
        pos: usize,
        _ctx: &rustyline::Context<'_>,
    ) -> rustyline::Result<(usize, Vec<Pair>)> {
        let (start, found) = complete_word(&self.words, line, pos);
        Ok((
            start,
            found
                .into_iter()
                .map(|w| Pair {
                    display: w.clone(),
                    replacement: w,
                })
                .collect(),
        ))
    }
}

/// `$DRIVE_HISTORY` (empty disables), else `$XDG_STATE_HOME/drive/history`,
/// else `~/.local/state/drive/history`.
pub fn history_path() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("DRIVE_HISTORY") {
        return (!path.is_empty()).then(|| PathBuf::from(path));
    }
    let state = std::env::var_os("XDG_STATE_HOME")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/state")))?;
    Some(state.join("drive/history"))
}

fn save_history(history: &mut DefaultHistory, path: Option<&Path>) {
    let Some(path) = path else { return };
    if let Some(dir) = path.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    if let Err(e) = history.save(path) {
        tracing::warn!("cannot save the REPL history to {}: {e}", path.display());
    }
}

fn print_reply(reply: &Reply) {
    match reply {
        Reply::Out(text) => println!("{text}"),
        Reply::Err(text) => eprintln!("{text}"),
        Reply::Quiet | Reply::Quit => {}
    }
}

/// Reads inputs from a pipe: no prompts; history only when
/// `$DRIVE_HISTORY` names a file.
pub fn piped(session: &mut Session, input: impl BufRead) -> anyhow::Result<()> {
    let history_file = std::env::var_os("DRIVE_HISTORY")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from);
    let mut history = DefaultHistory::new();
    if let Some(path) = &history_file {
        let _ = history.load(path);
    }
    let mut buffer = String::new();
    for line in input.lines() {
        let line = line?;
        if !buffer.is_empty() {
            buffer.push('\n');
        }
        buffer.push_str(&line);
        if session.is_incomplete(&buffer) {
            continue;
        }
        let input = std::mem::take(&mut buffer);
        if !input.trim().is_empty() && history_file.is_some() {
            history.add(&input)?;
        }
        let reply = session.handle(&input);
        print_reply(&reply);
        if reply == Reply::Quit {
            break;
        }
    }
    if !buffer.trim().is_empty() {
        // Unfinished at the end of input: report why it does not parse.
        print_reply(&session.handle(&buffer));
    }
    save_history(&mut history, history_file.as_deref());
    Ok(())
}

/// The terminal session: rustyline with history and completion.
fn interactive(session: &mut Session) -> anyhow::Result<()> {
    use rustyline::error::ReadlineError;
    let config = rustyline::Config::builder()
        .auto_add_history(false)
        .completion_type(rustyline::CompletionType::List)
        .build();
    let mut rl: rustyline::Editor<ReplHelper, DefaultHistory> =
        rustyline::Editor::with_config(config)?;
    rl.set_helper(Some(ReplHelper {
        words: session.completions(),
    }));
    let history = history_path();
    if let Some(path) = &history {
        let _ = rl.load_history(path);
    }
    println!(
        "drive {} repl (libtorch {}, {}). :help for help, :quit to leave.",
        env!("CARGO_PKG_VERSION"),
        crate::device::libtorch_version(),
        crate::device::device_name(crate::device::default_device())
    );
    let mut buffer = String::new();
    loop {
        let prompt = if buffer.is_empty() {
            "drive> "
        } else {
            "  ...> "
        };
        match rl.readline(prompt) {
            Ok(line) => {
                if !buffer.is_empty() {
                    buffer.push('\n');
                }
                buffer.push_str(&line);
                if session.is_incomplete(&buffer) {
                    continue;
                }
                let input = std::mem::take(&mut buffer);
                if !input.trim().is_empty() {
                    rl.add_history_entry(input.as_str())?;
                    save_history(rl.history_mut(), history.as_deref());
                }
                let reply = session.handle(&input);
                print_reply(&reply);
                if reply == Reply::Quit {
                    break;
                }
                if let Some(helper) = rl.helper_mut() {
                    helper.words = session.completions();
                }
            }
            Err(ReadlineError::Interrupted) => {
                if !buffer.is_empty() {
                    println!("(input cancelled)");
                }
                buffer.clear();
            }
            Err(ReadlineError::Eof) => break,
            Err(e) => return Err(e.into()),
        }
    }
    save_history(rl.history_mut(), history.as_deref());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::{Output, RuntimeOptions};

    fn session() -> Session {
        Session::new(Runtime::new(RuntimeOptions {
            output: Output::Capture(Default::default()),
            ..Default::default()
        }))
    }

    #[test]
    fn unfinished_input_continues() {
        let s = session();
        assert!(s.is_incomplete("fn f(x) {"));
        assert!(s.is_incomplete("let a = [1,\n2,"));
        assert!(s.is_incomplete("let s = \"abc"));
        assert!(!s.is_incomplete("fn f(x) { x }"));
        assert!(
            !s.is_incomplete("let a = ;"),
            "a plain syntax error is not unfinished"
        );
        assert!(!s.is_incomplete("let s = \"{\";"));
        assert!(!s.is_incomplete(":type {"));
    }

    #[test]
    fn scope_functions_and_errors_persist_correctly() {
        let mut s = session();
        assert_eq!(s.handle("let x = 20;"), Reply::Quiet);
        assert_eq!(s.handle("fn twice(v) { v * 2 }"), Reply::Quiet);
        assert_eq!(s.handle("twice(x) + 2"), Reply::Out("=> 42".into()));
        assert!(matches!(s.handle("no_such_var + 1"), Reply::Err(e) if e.contains("<repl:4>:1:1")));
        assert_eq!(s.handle("x"), Reply::Out("=> 20".into()));
        assert_eq!(s.handle(":type x"), Reply::Out("i64".into()));
        assert_eq!(
            s.handle(":type zeros([2, 3])"),
            Reply::Out("Tensor [2, 3] float32 cpu".into())
        );
        assert_eq!(s.handle(":quit"), Reply::Quit);
    }

    #[test]
    fn completes_functions_commands_and_variables() {
        let mut s = session();
        s.handle("let my_var = 1;");
        let words = s.completions();
        let (start, found) = complete_word(&words, "let y = sigm", 12);
        assert_eq!((start, found), (8, vec!["sigmoid".to_string()]));
        let (_, found) = complete_word(&words, "my_v", 4);
        assert_eq!(found, vec!["my_var".to_string()]);
        let (_, found) = complete_word(&words, "t.logsum", 8);
        assert_eq!(found, vec!["logsumexp".to_string()]);
        let (start, found) = complete_word(&words, ":ty", 3);
        assert_eq!((start, found), (0, vec![":type".to_string()]));
        assert!(
            words.contains(&"shape".to_string()),
            "properties complete too"
        );
    }
}
