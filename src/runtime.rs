//! The one Rhai engine shared by `drive run`, `drive check`, the REPL and
//! the script tests.
//!
//! [`Runtime::new`] builds it once: strict variables, sandbox [`Limits`],
//! the script API of every layer (`script::register_all`), the run context
//! (`--set`, seed, run dir), module imports, and Ctrl-C handling. After
//! that only the REPL changes it, to keep its imports across inputs
//! ([`Runtime::keep_imports`]).
//!
//! `import "name" as m;` looks for `name.rhai` in the importing file's
//! folder, then in the override folder (`--stdlib DIR` or `DRIVE_STDLIB`),
//! then in the standard library embedded in the binary (`stdlib/`).

pub mod probe;

use crate::script::context::RunContext;
use crate::settings::Settings;
use rhai::module_resolvers::ModuleResolver;
use rhai::Shared;
use rhai::{Dynamic, Engine, EvalAltResult, Module, ParseError, Position, Scope, AST};

/// A compiled module as Rhai shares it between imports.
type SharedModule = Shared<Module>;
use crate::interrupts::{install_interrupt_handler, interrupt_exit_code, stop_requested};
use crate::stdlib::EMBEDDED_STDLIB;
use std::cell::RefCell;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// How embedded modules are named in errors: `<stdlib>/train.rhai`.
const EMBEDDED_PREFIX: &str = "<stdlib>/";

// ---- options --------------------------------------------------------------

/// Sandbox limits. The defaults let real training loops run for days:
/// no operation limit unless one is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Operations before the script is stopped; 0 = no limit.
    pub max_operations: u64,
    /// Nested function calls.
    pub max_call_depth: usize,
    /// Nested expressions (at top level; functions get half).
    pub max_expr_depth: usize,
    /// Characters in one string.
    pub max_string_size: usize,
    /// Items in one array.
    pub max_array_size: usize,
    /// Entries in one object map.
    pub max_map_size: usize,
    /// Elements of one tensor a script makes (0 = no limit); see
    /// [`crate::script::sizes`].
    pub max_tensor_elements: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_operations: 0,
            max_call_depth: 256,
            max_expr_depth: 128,
            max_string_size: 64 << 20,
            max_array_size: 10_000_000,
            max_map_size: 1_000_000,
            max_tensor_elements: crate::script::sizes::DEFAULT_MAX_TENSOR_ELEMENTS,
        }
    }
}

/// Where `print` and `debug` output goes.
#[derive(Clone, Default)]
pub enum Output {
    /// print to stdout, debug to stderr.
    #[default]
    Std,
    /// Both into a buffer (the script test harness).
    Capture(Rc<RefCell<String>>),
}

/// Everything that shapes one engine.
#[derive(Clone, Default)]
pub struct RuntimeOptions {
    pub limits: Limits,
    /// Module override folder; `None` reads `DRIVE_STDLIB`.
    pub stdlib_dir: Option<PathBuf>,
    /// The `--set` values.
    pub settings: Settings,
    /// The seed scripts see and libtorch is seeded with (via `device::set_seed`).
    pub seed: u64,
    /// `--run-dir`; `None` gives `runs/<script>/<utc time>` on first use.
    pub run_dir: Option<PathBuf>,
    /// The script's file name stem, for the default run dir.
    pub script_stem: Option<String>,
    pub output: Output,
    /// The files scripts may touch; `None` is unrestricted (the library
    /// default: the command line passes its own, see
    /// [`crate::script::permissions`]).
    pub permissions: Option<crate::script::permissions::Permissions>,
}

// ---- errors ---------------------------------------------------------------

/// What went wrong, for exit codes and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The file could not be read.
    Io,
    /// A syntax (or strict-variable) error found at compile time.
    Syntax,
    /// An error while running.
    Runtime,
    /// The operation limit ran out.
    OperationLimit,
    /// Stopped by Ctrl-C / SIGTERM.
    Interrupted,
}

/// A file:line:col location in a script.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub file: String,
    pub line: usize,
    pub column: usize,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.column)
    }
}

/// A script error, rendered with its location, the offending source line
/// and the chain of calls and imports it passed through.
#[derive(Debug, Clone)]
pub struct ScriptError {
    pub kind: ErrorKind,
    /// The error itself, without location.
    pub message: String,
    /// Where it happened (innermost).
    pub location: Option<Location>,
    report: String,
}

impl ScriptError {
    /// The process exit status for this error: 128 + the signal's number
    /// for an interrupt (130 for SIGINT, 143 for SIGTERM), else 1.
    pub fn exit_code(&self) -> i32 {
        match self.kind {
            ErrorKind::Interrupted => interrupt_exit_code(),
            _ => 1,
        }
    }
}

impl fmt::Display for ScriptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.report)
    }
}

impl std::error::Error for ScriptError {}

/// The text of every file compiled so far, to quote source lines in errors.
#[derive(Default)]
struct Sources(RefCell<HashMap<String, Rc<str>>>);

impl Sources {
    fn insert(&self, name: &str, text: &str) {
        self.0.borrow_mut().insert(name.to_string(), text.into());
    }

    fn line(&self, file: &str, line: usize) -> Option<String> {
        let map = self.0.borrow();
        map.get(file)
            .and_then(|text| text.lines().nth(line.checked_sub(1)?))
            .map(str::to_string)
    }
}

// ---- module resolution ------------------------------------------------------

/// Finds module sources: importing file's folder, override folder, embedded.
struct Resolver {
    override_dir: Option<PathBuf>,
    sources: Rc<Sources>,
    cache: RefCell<HashMap<String, SharedModule>>,
    loading: RefCell<HashSet<String>>,
}

impl Resolver {
    /// The display name and text of module `path` imported from `importer`;
    /// an error when the file found may not be read (see
    /// [`crate::script::permissions`]).
    fn find(&self, importer: Option<&str>, path: &str) -> Result<Option<(String, String)>, String> {
        let file = if path.ends_with(".rhai") {
            path.to_string()
        } else {
            format!("{path}.rhai")
        };
        let mut dirs = Vec::new();
        match importer {
            Some(src) if src.starts_with(EMBEDDED_PREFIX) => {}
            Some(src) => dirs.push(
                Path::new(src)
                    .parent()
                    .unwrap_or(Path::new(""))
                    .to_path_buf(),
            ),
            None => dirs.push(PathBuf::new()),
        }
        dirs.extend(self.override_dir.clone());
        for dir in dirs {
            let candidate = dir.join(&file);
            if !candidate.is_file() {
                continue;
            }
            let what = format!("import \"{path}\"");
            // Read through the opened file, so the checked file is the one read.
            let file = crate::script::permissions::grant_read(&what, &candidate)
                .and_then(|g| g.open_read())
                .map_err(|e| e.to_string())?;
            return script_text(&candidate, file)
                .map(|text| Some((candidate.display().to_string(), text)))
                .map_err(|why| format!("{what}: cannot read {}: {why}", candidate.display()));
        }
        let name = file.trim_end_matches(".rhai");
        Ok(EMBEDDED_STDLIB
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| (format!("{EMBEDDED_PREFIX}{n}.rhai"), text.to_string())))
    }

    fn searched(&self, importer: Option<&str>) -> String {
        let mut places = Vec::new();
        match importer {
            Some(src) if src.starts_with(EMBEDDED_PREFIX) => {}
            Some(src) => places.push(
                Path::new(src)
                    .parent()
                    .map(|p| p.display().to_string())
                    .filter(|p| !p.is_empty())
                    .unwrap_or_else(|| ".".into()),
            ),
            None => places.push(".".into()),
        }
        if let Some(dir) = &self.override_dir {
            places.push(dir.display().to_string());
        }
        let names: Vec<&str> = EMBEDDED_STDLIB.iter().map(|(n, _)| *n).collect();
        places.push(format!("the embedded stdlib ({})", names.join(", ")));
        places.join(", ")
    }
}

impl ModuleResolver for Resolver {
    fn resolve(
        &self,
        engine: &Engine,
        source: Option<&str>,
        path: &str,
        pos: Position,
    ) -> Result<SharedModule, Box<EvalAltResult>> {
        let Some((name, text)) = self.find(source, path)? else {
            return Err(format!(
                "module `{path}` not found (looked in {})",
                self.searched(source)
            )
            .into());
        };
        if let Some(module) = self.cache.borrow().get(&name) {
            return Ok(module.clone());
        }
        if !self.loading.borrow_mut().insert(name.clone()) {
            return Err(format!("module `{name}` imports itself (an import cycle)").into());
        }
        self.sources.insert(&name, &text);
        let result = (|| {
            let mut ast = engine
                .compile(&text)
                .map_err(|e| Box::new(EvalAltResult::ErrorParsing(*e.0, e.1)))?;
            ast.set_source(name.as_str());
            let mut module = Module::eval_ast_as_new(Scope::new(), &ast, engine)?;
            module.set_id(name.as_str());
            module.build_index();
            Ok::<_, Box<EvalAltResult>>(SharedModule::from(module))
        })();
        self.loading.borrow_mut().remove(&name);
        let module =
            result.map_err(|e| Box::new(EvalAltResult::ErrorInModule(name.clone(), e, pos)))?;
        self.cache.borrow_mut().insert(name, module.clone());
        Ok(module)
    }
}

// ---- the runtime ------------------------------------------------------------

/// One configured engine plus what error reports need.
pub struct Runtime {
    engine: Engine,
    sources: Rc<Sources>,
    resolver_dirs: Option<PathBuf>,
    context: Rc<RunContext>,
    limits: Limits,
}

impl Runtime {
    /// Builds the engine. Installs the Ctrl-C handler (once per process).
    pub fn new(options: RuntimeOptions) -> Self {
        install_interrupt_handler();
        let limits = options.limits;
        let mut engine = Engine::new();
        engine.set_strict_variables(true);
        engine
            .set_max_operations(limits.max_operations)
            .set_max_call_levels(limits.max_call_depth)
            .set_max_expr_depths(limits.max_expr_depth, (limits.max_expr_depth / 2).max(8))
            .set_max_string_size(limits.max_string_size)
            .set_max_array_size(limits.max_array_size)
            .set_max_map_size(limits.max_map_size);
        crate::script::sizes::set_limits(crate::script::sizes::SizeLimits {
            max_tensor_elements: limits.max_tensor_elements,
            max_array_size: limits.max_array_size as u64,
        });
        engine.on_progress(|_| stop_requested().then(|| Dynamic::from("interrupted")));
        match options.output {
            Output::Std => {
                engine.on_print(|text| println!("{text}"));
                engine.on_debug(|text, source, pos| eprintln!("{}", debug_line(text, source, pos)));
            }
            Output::Capture(buffer) => {
                let b = buffer.clone();
                engine.on_print(move |text| {
                    let mut b = b.borrow_mut();
                    b.push_str(text);
                    b.push('\n');
                });
                engine.on_debug(move |text, source, pos| {
                    let mut b = buffer.borrow_mut();
                    b.push_str(&debug_line(text, source, pos));
                    b.push('\n');
                });
            }
        }
        let sources = Rc::new(Sources::default());
        let override_dir = options
            .stdlib_dir
            .or_else(|| std::env::var_os("DRIVE_STDLIB").map(PathBuf::from));
        engine.set_module_resolver(Resolver {
            override_dir: override_dir.clone(),
            sources: sources.clone(),
            cache: RefCell::default(),
            loading: RefCell::default(),
        });
        crate::script::register_all(&mut engine);
        // A script's sweep() checks its runs' settings by running the
        // script, which only the runtime can: it hands that down.
        crate::script::sweep_api::install_probe(|bound| Box::new(probe::ScriptProbe { bound }));
        let stem = options.script_stem.unwrap_or_else(|| "repl".into());
        let context = Rc::new(RunContext::new(
            options.settings,
            options.seed,
            options.run_dir,
            &stem,
        ));
        crate::script::context::register(&mut engine, context.clone());
        crate::script::train_config::register(&mut engine, context.clone());
        crate::script::permissions::install(options.permissions, context.clone());
        Runtime {
            engine,
            sources,
            resolver_dirs: override_dir,
            context,
            limits,
        }
    }

    /// The engine (for the REPL, docs and tests).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The module override folder in use, if any.
    pub fn stdlib_dir(&self) -> Option<&Path> {
        self.resolver_dirs.as_deref()
    }

    /// Reads and compiles a script file against the `--set` constants
    /// (see [`Runtime::settings_scope`]).
    pub fn compile_file(&self, path: &Path) -> Result<AST, ScriptError> {
        let name = path.display().to_string();
        let text = read_script(path)?;
        let ast = self.compile_source(&name, &text, &self.settings_scope())?;
        self.mark_constants_read(&text);
        Ok(ast)
    }

    /// A scope holding every `--set key=value` whose key is a valid name as
    /// the typed constant `key`; main scripts run in it.
    pub fn settings_scope(&self) -> Scope<'static> {
        let mut scope = Scope::new();
        for (key, value) in self.context.settings().iter() {
            if crate::settings::is_identifier(key) {
                scope.push_constant_dynamic(key.to_string(), value.clone());
            }
        }
        scope
    }

    /// Counts a `--set` constant as read when the script names it (the
    /// typo guard; the optimiser folds constants away, so the AST cannot tell).
    fn mark_constants_read(&self, text: &str) {
        for key in self.context.settings().keys() {
            if crate::settings::is_identifier(key) && mentions(text, key) {
                self.context.mark_read(key);
            }
        }
    }

    /// The run context (settings, seed, run dir) scripts see.
    pub fn context(&self) -> &RunContext {
        &self.context
    }

    /// Makes the top-level `import "m" as name;` of an evaluated AST
    /// visible to later inputs (the REPL keeps imports across lines).
    /// Returns the aliases kept.
    pub fn keep_imports(&mut self, ast: &AST) -> Result<Vec<String>, ScriptError> {
        use rhai::{Expr, Stmt};
        let source = ast.source().unwrap_or("<repl>").to_string();
        let mut kept = Vec::new();
        for stmt in ast.statements() {
            let Stmt::Import(import, pos) = stmt else {
                continue;
            };
            let (Expr::StringConstant(path, _), alias) = (&import.0, &import.1) else {
                continue;
            };
            if alias.name.is_empty() {
                continue;
            }
            let module = self
                .engine
                .module_resolver()
                .resolve(&self.engine, Some(&source), path, *pos)
                .map_err(|e| self.script_error(&source, &e))?;
            self.engine
                .register_static_module(alias.name.as_str(), module);
            kept.push(alias.name.to_string());
        }
        Ok(kept)
    }

    /// Compiles `text` (named `name` in errors) against the variables of `scope`.
    pub fn compile_source(
        &self,
        name: &str,
        text: &str,
        scope: &Scope,
    ) -> Result<AST, ScriptError> {
        self.sources.insert(name, text);
        // Compile against the names as plain variables: strict variables
        // needs them declared, but rhai's optimiser substitutes a scope's
        // constants into the script, also where a loop variable or parameter
        // of the same name hides it (`--set k=5` made every `for k in ..` see
        // 5). Run in `scope`, they stay constants.
        let mut names = Scope::new();
        for (key, _, value) in scope.iter_raw() {
            names.push_dynamic(key.to_string(), value.clone());
        }
        let mut ast = self
            .engine
            .compile_with_scope(&names, text)
            .map_err(|e| self.parse_error(name, &e))?;
        ast.set_source(name);
        Ok(ast)
    }

    /// Runs a compiled script in `scope`, returning its last value.
    pub fn eval_ast(&self, scope: &mut Scope, ast: &AST) -> Result<Dynamic, ScriptError> {
        let main = ast.source().unwrap_or("<script>").to_string();
        self.engine
            .eval_ast_with_scope::<Dynamic>(scope, ast)
            .map_err(|e| self.script_error(&main, &e))
    }

    /// Compiles and runs a script file; warns about `--set` keys it never read.
    pub fn run_file(&self, path: &Path) -> Result<Dynamic, ScriptError> {
        let ast = self.compile_file(path)?;
        let result = self.eval_ast(&mut self.settings_scope(), &ast);
        for key in self.context.unread_settings() {
            tracing::warn!("--set {key}=... was never read by the script (a typo?)");
        }
        result
    }

    /// Compiles a script and every module it imports by a literal name,
    /// without running anything. Returns the files checked.
    pub fn check_file(&self, path: &Path) -> Result<Vec<String>, ScriptError> {
        let ast = self.compile_file(path)?;
        let mut checked = vec![path.display().to_string()];
        let mut seen = BTreeSet::new();
        let mut pending = vec![(ast, path.display().to_string())];
        let resolver = Resolver {
            override_dir: self.resolver_dirs.clone(),
            sources: self.sources.clone(),
            cache: RefCell::default(),
            loading: RefCell::default(),
        };
        while let Some((ast, file)) = pending.pop() {
            for (import, pos) in literal_imports(&ast) {
                let found = resolver.find(Some(&file), &import).map_err(|refusal| {
                    self.located(ErrorKind::Syntax, refusal, &file, pos, Vec::new())
                })?;
                let Some((name, text)) = found else {
                    return Err(self.located(
                        ErrorKind::Syntax,
                        format!(
                            "module `{import}` not found (looked in {})",
                            resolver.searched(Some(&file))
                        ),
                        &file,
                        pos,
                        Vec::new(),
                    ));
                };
                if seen.insert(name.clone()) {
                    let module_ast = self.compile_source(&name, &text, &Scope::new())?;
                    checked.push(name.clone());
                    pending.push((module_ast, name));
                }
            }
        }
        Ok(checked)
    }

    /// Every function a script can call (native ones, not operators'
    /// internal names), sorted: what `drive doc` must list.
    pub fn function_names(&self) -> BTreeSet<String> {
        crate::script::docs::functions(&self.engine)
            .into_iter()
            .map(|f| f.name)
            .collect()
    }

    fn parse_error(&self, file: &str, e: &ParseError) -> ScriptError {
        self.located(
            ErrorKind::Syntax,
            format!("syntax error: {}", e.0),
            file,
            e.1,
            Vec::new(),
        )
    }

    /// Turns an engine error into a report, following calls and imports
    /// down to where it happened.
    pub fn script_error(&self, main_file: &str, err: &EvalAltResult) -> ScriptError {
        let mut file = main_file.to_string();
        let mut frames = Vec::new();
        let mut e = err;
        loop {
            match e {
                EvalAltResult::ErrorInFunctionCall(name, src, inner, pos) => {
                    let what = if name.starts_with("anon$") {
                        "a closure".to_string()
                    } else {
                        format!("function `{name}`")
                    };
                    frames.push(format!("in {what}, called at {}", at(&file, *pos)));
                    if !src.is_empty() {
                        file = src.clone();
                    }
                    e = inner;
                }
                EvalAltResult::ErrorInModule(name, inner, pos) => {
                    frames.push(format!("in module {name}, imported at {}", at(&file, *pos)));
                    file = name.clone();
                    e = inner;
                }
                _ => break,
            }
        }
        let (kind, message) = match e {
            EvalAltResult::ErrorParsing(p, _) => (ErrorKind::Syntax, format!("syntax error: {p}")),
            EvalAltResult::ErrorTooManyOperations(_) => (
                ErrorKind::OperationLimit,
                format!(
                    "the script exceeded its operation limit of {} operations (raise it with --max-operations N; 0 means no limit)",
                    self.limits.max_operations
                ),
            ),
            EvalAltResult::ErrorTerminated(..) => (
                ErrorKind::Interrupted,
                "interrupted (Ctrl-C / SIGTERM); stopped between operations".to_string(),
            ),
            EvalAltResult::ErrorStackOverflow(_) => (
                ErrorKind::Runtime,
                format!(
                    "calls nested deeper than {} (--max-call-depth)",
                    self.limits.max_call_depth
                ),
            ),
            other => (ErrorKind::Runtime, crate::script::args::bare_message(other)),
        };
        frames.reverse();
        self.located(kind, message, &file, e.position(), frames)
    }

    fn located(
        &self,
        kind: ErrorKind,
        message: String,
        file: &str,
        pos: Position,
        frames: Vec<String>,
    ) -> ScriptError {
        let location = pos.line().map(|line| Location {
            file: file.to_string(),
            line,
            column: pos.position().unwrap_or(1),
        });
        let mut report = format!("error: {message}");
        if let Some(loc) = &location {
            report += &format!("\n  --> {loc}");
            if let Some(source_line) = self.sources.line(&loc.file, loc.line) {
                let gutter = loc.line.to_string();
                let pad = " ".repeat(gutter.len());
                // Keep tabs so the caret lines up under the offending column.
                let indent: String = source_line
                    .chars()
                    .take(loc.column.saturating_sub(1))
                    .map(|c| if c == '\t' { '\t' } else { ' ' })
                    .collect();
                report += &format!("\n{pad} |\n{gutter} | {source_line}\n{pad} | {indent}^");
            }
        } else if !file.is_empty() {
            report += &format!("\n  --> {file}");
        }
        for frame in &frames {
            report += &format!("\n  = {frame}");
        }
        ScriptError {
            kind,
            message,
            location,
            report,
        }
    }
}

/// The largest script or module file drive reads: far above any real
/// script, and a stop for `/dev/zero` or a huge file.
pub const MAX_SCRIPT_BYTES: u64 = 16 << 20;

/// The text of an open script file: a regular file of at most
/// [`MAX_SCRIPT_BYTES`] in UTF-8, else why not.
fn script_text(path: &Path, file: std::fs::File) -> Result<String, String> {
    let meta = file.metadata().map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > MAX_SCRIPT_BYTES {
        return Err(format!(
            "{} bytes, more than a script may have ({MAX_SCRIPT_BYTES})",
            meta.len()
        ));
    }
    let bytes =
        crate::beneath::read_limited(file, MAX_SCRIPT_BYTES, path).map_err(|e| format!("{e:#}"))?;
    String::from_utf8(bytes).map_err(|_| "not UTF-8 text".into())
}

fn io_error(name: &str, why: &str) -> ScriptError {
    ScriptError {
        kind: ErrorKind::Io,
        message: format!("cannot read script {name}: {why}"),
        location: None,
        report: format!("error: cannot read script {name}: {why}"),
    }
}

/// Reads a script, with a clear error for a missing, unreadable, special
/// (`/dev/zero`) or oversized file.
pub fn read_script(path: &Path) -> Result<String, ScriptError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| {
        let why = if e.kind() == std::io::ErrorKind::NotFound {
            "no such file".to_string()
        } else {
            e.to_string()
        };
        io_error(&name, &why)
    })?;
    script_text(path, file).map_err(|why| io_error(&name, &why))
}

/// Reads a script the running script asked for (the REPL's `:load`):
/// refused unless its permissions allow reading it, and read through the
/// file opened beneath the allowed folder.
pub fn read_allowed_script(op: &str, path: &Path) -> Result<String, ScriptError> {
    let name = path.display().to_string();
    let file = crate::script::permissions::grant_read(op, path)
        .and_then(|g| g.open_read())
        .map_err(|e| io_error(&name, &e.to_string()))?;
    script_text(path, file).map_err(|why| io_error(&name, &why))
}

/// Whether `text` contains `word` as a whole identifier.
fn mentions(text: &str, word: &str) -> bool {
    let is_ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    text.match_indices(word).any(|(at, _)| {
        let before = text[..at].chars().next_back();
        let after = text[at + word.len()..].chars().next();
        !before.is_some_and(is_ident) && !after.is_some_and(is_ident)
    })
}

fn at(file: &str, pos: Position) -> String {
    match (pos.line(), pos.position()) {
        (Some(l), Some(c)) => format!("{file}:{l}:{c}"),
        (Some(l), None) => format!("{file}:{l}"),
        _ => file.to_string(),
    }
}

fn debug_line(text: &str, source: Option<&str>, pos: Position) -> String {
    match (source, pos.line()) {
        (Some(src), Some(_)) => format!("[{}] {text}", at(src, pos)),
        (None, Some(_)) => format!("[{}] {text}", at("<script>", pos)),
        _ => text.to_string(),
    }
}

/// The modules an AST imports by a literal name, with their positions.
fn literal_imports(ast: &AST) -> Vec<(String, Position)> {
    use rhai::{ASTNode, Expr, Stmt};
    let mut found = Vec::new();
    ast.walk(&mut |path: &[ASTNode]| {
        if let Some(ASTNode::Stmt(Stmt::Import(import, pos))) = path.last() {
            if let Expr::StringConstant(name, _) = &import.0 {
                found.push((name.to_string(), *pos));
            }
        }
        true
    });
    found
}

/// The stack of the thread scripts run on ([`with_large_stack`]).
pub const SCRIPT_STACK_BYTES: usize = 512 << 20;

/// The deepest `--max-call-depth` the script stack holds with room to
/// spare. Measured (debug build): a recursion whose every level sits inside
/// the deepest expression a function allows (27 nested `(.. + 1)`) overflowed
/// the 512 MiB stack at about 11,000 levels, through a closure called by a
/// native function (`no_grad`) at about 12,000, plain recursion at 113,000.
/// The cap keeps a margin of 4 over the worst case.
pub const MAX_CALL_DEPTH: usize = 2_500;

/// The exit status of a panic caught at the top (EX_SOFTWARE): a bug in
/// drive, never a script's fault.
pub const EXIT_INTERNAL_ERROR: i32 = 70;

/// The message for a panic caught at the top of a script run.
pub fn internal_error(panic: &(dyn std::any::Any + Send)) -> String {
    let what = panic
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| panic.downcast_ref::<&str>().copied())
        .unwrap_or("a panic");
    format!("internal error in drive (a bug; please report it with the script): {what}")
}

/// Runs `f` on a thread with a large stack, so deep script recursion hits
/// the call-depth limit (a clear error) before the native stack.
pub fn with_large_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .name("drive-script".into())
        .stack_size(SCRIPT_STACK_BYTES)
        .spawn(f)
        .expect("spawn the script thread")
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn runtime(limits: Limits) -> (Runtime, Rc<RefCell<String>>) {
        let out = Rc::new(RefCell::new(String::new()));
        let rt = Runtime::new(RuntimeOptions {
            limits,
            output: Output::Capture(out.clone()),
            ..Default::default()
        });
        (rt, out)
    }

    fn eval(rt: &Runtime, text: &str) -> Result<Dynamic, ScriptError> {
        let ast = rt.compile_source("t.rhai", text, &Scope::new())?;
        rt.eval_ast(&mut Scope::new(), &ast)
    }

    #[test]
    fn op_limit_stops_a_runaway_loop() {
        let (rt, _) = runtime(Limits {
            max_operations: 10_000,
            ..Default::default()
        });
        let err = eval(&rt, "let i = 0;\nloop { i += 1; }").unwrap_err();
        assert_eq!(err.kind, ErrorKind::OperationLimit);
        assert!(
            err.to_string().contains("operation limit of 10000"),
            "{err}"
        );
    }

    #[test]
    fn no_op_limit_by_default() {
        let (rt, _) = runtime(Limits::default());
        let v = eval(&rt, "let n = 0; for i in 0..200000 { n += 1; } n").unwrap();
        assert_eq!(v.as_int(), Ok(200000));
    }

    #[test]
    fn errors_carry_file_line_col_and_source() {
        let (rt, _) = runtime(Limits::default());
        let err = eval(&rt, "let a = 1;\nfn f(x) {\n    x + missing_fn(x)\n}\nf(a)").unwrap_err();
        let loc = err.location.clone().unwrap();
        assert_eq!(
            (loc.file.as_str(), loc.line, loc.column),
            ("t.rhai", 3, 9),
            "{err}"
        );
        assert!(err.to_string().contains("x + missing_fn(x)"), "{err}");
        assert!(
            err.to_string()
                .contains("function `f`, called at t.rhai:5:1"),
            "{err}"
        );
    }

    #[test]
    fn strict_variables_fail_at_compile_time() {
        let (rt, _) = runtime(Limits::default());
        let err = eval(&rt, "let a = 1;\nprint(b);").unwrap_err();
        assert_eq!(err.kind, ErrorKind::Syntax);
        assert_eq!(err.location.unwrap().line, 2);
    }

    #[test]
    fn deep_recursion_is_a_clear_error() {
        let (rt, _) = runtime(Limits {
            max_call_depth: 50,
            ..Default::default()
        });
        let err = eval(&rt, "fn r(n) { r(n + 1) }\nr(0)").unwrap_err();
        assert!(err.to_string().contains("deeper than 50"), "{err}");
    }

    #[test]
    fn embedded_stdlib_imports() {
        let (rt, _) = runtime(Limits::default());
        let v = eval(&rt, "import \"util\" as util;\nutil::mean([1.0, 2.0, 3.0])").unwrap();
        assert_eq!(v.as_float(), Ok(2.0));
        let err = eval(&rt, "import \"no_such_module\" as m;\n1").unwrap_err();
        assert!(err.to_string().contains("no_such_module"), "{err}");
    }

    #[test]
    fn settings_are_typed_constants() {
        let dir = std::env::temp_dir().join(format!("drive-rt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let script = dir.join("s.rhai");
        std::fs::write(
            &script,
            "if type_of(steps) != \"i64\" { throw \"type\"; }\nsteps * 2 + setting(\"lr\", 0.5)",
        )
        .unwrap();
        let rt = Runtime::new(RuntimeOptions {
            settings: Settings::parse(&["steps=3", "lr=1", "stpes=4", "env.task=x"]).unwrap(),
            ..Default::default()
        });
        let v = rt.run_file(&script).unwrap();
        assert_eq!(v.as_float(), Ok(7.0));
        let unread = rt.context().unread_settings();
        assert_eq!(unread, vec!["env.task".to_string(), "stpes".to_string()]);
        assert!(
            mentions("a steps b", "steps")
                && !mentions("a_steps", "steps")
                && !mentions("stepsx", "steps")
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn kept_imports_outlive_their_input() {
        let (mut rt, _) = runtime(Limits::default());
        let ast = rt
            .compile_source("<repl:1>", "import \"util\" as u;", &Scope::new())
            .unwrap();
        let _ = rt.eval_ast(&mut Scope::new(), &ast).unwrap();
        assert_eq!(rt.keep_imports(&ast).unwrap(), vec!["u".to_string()]);
        let v = eval(&rt, "u::mean([2.0, 4.0])").unwrap();
        assert_eq!(v.as_float(), Ok(3.0));
    }

    #[test]
    fn missing_file_is_a_clear_error() {
        let (rt, _) = runtime(Limits::default());
        let err = rt.run_file(Path::new("/no/such/script.rhai")).unwrap_err();
        assert_eq!(err.kind, ErrorKind::Io);
        assert!(
            err.to_string()
                .contains("cannot read script /no/such/script.rhai: no such file"),
            "{err}"
        );
    }

    #[test]
    fn print_is_captured() {
        let (rt, out) = runtime(Limits::default());
        let _ = eval(&rt, "print(`x = ${1 + 1}`);").unwrap();
        assert_eq!(out.borrow().as_str(), "x = 2\n");
    }
}
