//! What a script knows about its run: the `--set` settings, the seed, the
//! device, the run directory, interrupts, a seeded random generator and
//! logging.
//!
//! Scripts read settings with a default, so the same script runs with and
//! without `--set`:
//!
//! ```rhai
//! let task = setting("task", "walker-walk");   // string
//! let steps = setting("steps", 100000);        // int
//! let lr = setting("lr", 6e-4);                // float (`--set lr=1` gives 1.0)
//! ```

use crate::script::args::ApiResult;
use crate::settings::Settings;
use rand::{Rng, SeedableRng};
use rand_distr::Distribution;
use rhai::{Dynamic, Engine, EvalAltResult, FuncRegistration, Map, FLOAT, INT};
use std::cell::RefCell;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::rc::Rc;

/// Shared state behind the run-context functions of one engine.
pub struct RunContext {
    settings: Settings,
    /// Keys the script has read, to warn about mistyped `--set` keys.
    read: RefCell<BTreeSet<String>>,
    seed: u64,
    run_dir: RefCell<Option<PathBuf>>,
    /// Used when no `--run-dir` was given: `runs/<script>/<utc time>`.
    script_stem: String,
    rng: RefCell<rand::rngs::StdRng>,
    /// A settings probe (`drive sweep` checking keys): `run_dir()` stops the
    /// script instead of creating a folder, and records that it got there.
    probe: std::cell::Cell<Probe>,
}

/// Where a settings probe is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Probe {
    Off,
    On,
    Reached,
}

/// The message a probe's stop at `run_dir()` carries.
pub const PROBE_STOP: &str = "settings probe: stopped where the run folder would open";

impl RunContext {
    /// The context of a run of `script_stem` (for the default run dir).
    pub fn new(settings: Settings, seed: u64, run_dir: Option<PathBuf>, script_stem: &str) -> Self {
        RunContext {
            settings,
            read: RefCell::new(BTreeSet::new()),
            seed,
            run_dir: RefCell::new(run_dir),
            script_stem: script_stem.to_string(),
            rng: RefCell::new(rand::rngs::StdRng::seed_from_u64(seed)),
            probe: std::cell::Cell::new(Probe::Off),
        }
    }

    /// Makes this a settings probe: the script runs until it asks for its
    /// run folder (`run_dir()`), which stops it (error [`PROBE_STOP`]) before
    /// anything is written. Then [`RunContext::unread_settings`] holds the
    /// `--set` keys the script never read on the way.
    pub fn start_probe(&self) {
        self.probe.set(Probe::On);
    }

    /// Whether a probe got as far as `run_dir()`.
    pub fn probe_reached(&self) -> bool {
        self.probe.get() == Probe::Reached
    }

    /// The `--set` values of this run.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Whether `--set key=...` was given (and records that `key` is read).
    pub fn has_setting(&self, key: &str) -> bool {
        self.mark_read(key);
        self.settings.get(key).is_some()
    }

    /// The run's seed (`--seed`).
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Records that the script uses `key` (directly as a constant).
    pub fn mark_read(&self, key: &str) {
        self.read.borrow_mut().insert(key.to_string());
    }

    /// `--set` keys that the script never read (likely typos).
    pub fn unread_settings(&self) -> Vec<String> {
        let read = self.read.borrow();
        self.settings
            .keys()
            .filter(|k| !read.contains(*k))
            .map(str::to_string)
            .collect()
    }

    /// The setting `key` typed like `default` (an int given for a float
    /// default widens; a mismatch is an error naming the key).
    pub fn setting(&self, key: &str, default: Dynamic) -> ApiResult<Dynamic> {
        self.read.borrow_mut().insert(key.to_string());
        let Some(given) = self.settings.get(key) else {
            return Ok(default);
        };
        if default.is_unit() || given.type_id() == default.type_id() {
            return Ok(given.clone());
        }
        if default.is::<FLOAT>() {
            if let Ok(i) = given.as_int() {
                return Ok(Dynamic::from_float(i as FLOAT));
            }
        }
        if default.is_string() {
            return Ok(Dynamic::from(given.to_string()));
        }
        Err(format!(
            "--set {key}={given}: expected {} like the script's default `{default}`, got {}",
            default.type_name(),
            given.type_name()
        )
        .into())
    }

    /// The run directory (chosen on first use: `--run-dir`, else
    /// `runs/<script>/<utc time>`), not created.
    pub fn run_dir_path(&self) -> PathBuf {
        self.run_dir
            .borrow_mut()
            .get_or_insert_with(|| {
                PathBuf::from("runs")
                    .join(&self.script_stem)
                    .join(crate::clock::utc_stamp())
            })
            .clone()
    }

    /// The run directory, created on first use.
    fn run_dir(&self) -> ApiResult<String> {
        if self.probe.get() != Probe::Off {
            self.probe.set(Probe::Reached);
            return Err(PROBE_STOP.into());
        }
        let dir = self.run_dir_path();
        // Refused when it is someone else's folder, marked as drive's else.
        crate::run::claim_folder(&dir)
            .map_err(|e| -> Box<EvalAltResult> { format!("run_dir: {e:#}").into() })?;
        Ok(dir.display().to_string())
    }
}

/// `args` as one POSIX shell command: the program by its file name, each
/// argument single-quoted unless it holds only characters a shell reads
/// literally.
pub fn command_line_text(args: &[String]) -> String {
    let plain = |a: &str| {
        !a.is_empty()
            && a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c))
    };
    let quote = |a: &str| {
        if plain(a) {
            a.to_string()
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    let mut words = Vec::with_capacity(args.len());
    if let Some(program) = args.first() {
        let name = std::path::Path::new(program)
            .file_name()
            .map_or(program.clone(), |n| n.to_string_lossy().into_owned());
        words.push(quote(&name));
    }
    words.extend(args.iter().skip(1).map(|a| quote(a)));
    words.join(" ")
}

/// Registers the run-context functions, bound to `ctx`.
pub fn register(engine: &mut Engine, ctx: Rc<RunContext>) {
    let c = ctx.clone();
    FuncRegistration::new("setting")
        .with_params_info(["key: &str", "default: Dynamic", "Dynamic"])
        .with_comments([
            "/// The `--set key=value` given for `key`, typed like `default`; `default` when not given.",
            "/// An int given for a float default becomes a float; other mismatches are errors.",
        ])
        .register_into_engine(engine, move |key: &str, default: Dynamic| c.setting(key, default));
    let c = ctx.clone();
    FuncRegistration::new("setting")
        .with_params_info(["key: &str", "Dynamic"])
        .with_comments([
            "/// The `--set key=value` given for `key`; an error when it was not given.",
        ])
        .register_into_engine(engine, move |key: &str| -> ApiResult<Dynamic> {
            c.read.borrow_mut().insert(key.to_string());
            c.settings.get(key).cloned().ok_or_else(|| {
                format!("setting `{key}` is required: pass --set {key}=VALUE").into()
            })
        });
    let c = ctx.clone();
    FuncRegistration::new("has_setting")
        .with_params_info(["key: &str", "bool"])
        .with_comments(["/// Whether `--set key=...` was given."])
        .register_into_engine(engine, move |key: &str| c.has_setting(key));
    let c = ctx.clone();
    FuncRegistration::new("settings")
        .with_params_info(["Map"])
        .with_comments(["/// Every `--set` value, as a map from key to typed value."])
        .register_into_engine(engine, move || -> Map {
            let mut read = c.read.borrow_mut();
            c.settings
                .iter()
                .map(|(k, v)| {
                    read.insert(k.to_string());
                    (k.into(), v.clone())
                })
                .collect()
        });
    let seed = ctx.seed;
    FuncRegistration::new("seed")
        .with_params_info(["INT"])
        .with_comments([
            "/// The run's seed (`--seed`, default 0); libtorch and `random()` are seeded with it.",
        ])
        .register_into_engine(engine, move || seed as INT);
    FuncRegistration::new("device")
        .with_params_info(["String"])
        .with_comments([
            "/// The default device new tensors go to: `\"cpu\"` or `\"cuda:N\"` (`--device`).",
        ])
        .register_into_engine(engine, || {
            crate::device::device_name(crate::device::default_device())
        });
    let c = ctx.clone();
    FuncRegistration::new("run_dir")
        .with_params_info(["String"])
        .with_comments([
            "/// The run's output folder (`--run-dir`, default `runs/<script>/<utc time>`), created on first use.",
        ])
        .register_into_engine(engine, move || c.run_dir());
    FuncRegistration::new("command_line")
        .with_params_info(["String"])
        .with_comments([
            "/// The command that started this process, quoted for a POSIX shell (`drive run s.rhai --set k=v`),",
            "/// so that a script can tell the user how to run it again (train.rhai's resume hint).",
        ])
        .register_into_engine(engine, || {
            let args: Vec<String> = std::env::args().collect();
            command_line_text(&args)
        });
    FuncRegistration::new("interrupted")
        .with_params_info(["bool"])
        .with_comments(["/// Whether Ctrl-C (or SIGTERM) has been received."])
        .register_into_engine(engine, crate::interrupts::interrupted);
    FuncRegistration::new("handle_interrupts")
        .with_params_info(["on: bool", "()"])
        .with_comments([
            "/// With `true`, the first Ctrl-C only sets `interrupted()` so the script can save and stop;",
            "/// a second Ctrl-C stops the script. With `false` (the default) the first one stops it.",
        ])
        .register_into_engine(engine, crate::interrupts::set_handles_interrupts);
    let c = ctx.clone();
    FuncRegistration::new("random")
        .with_params_info(["FLOAT"])
        .with_comments(["/// A uniform number in [0, 1) from the run's seeded generator."])
        .register_into_engine(engine, move || -> FLOAT { c.rng.borrow_mut().random() });
    let c = ctx.clone();
    FuncRegistration::new("random_int")
        .with_params_info(["low: INT", "high: INT", "INT"])
        .with_comments(["/// A uniform int in [low, high) from the run's seeded generator."])
        .register_into_engine(engine, move |low: INT, high: INT| -> ApiResult<INT> {
            if high <= low {
                return Err(format!("random_int: empty range [{low}, {high})").into());
            }
            Ok(c.rng.borrow_mut().random_range(low..high))
        });
    let c = ctx;
    FuncRegistration::new("random_normal")
        .with_params_info(["FLOAT"])
        .with_comments(["/// A standard Normal number from the run's seeded generator."])
        .register_into_engine(engine, move || -> FLOAT {
            rand_distr::StandardNormal.sample(&mut *c.rng.borrow_mut())
        });
    FuncRegistration::new("info")
        .with_params_info(["message: &str", "()"])
        .with_comments(["/// Logs `message` at info level (stderr; see `-v` and RUST_LOG)."])
        .register_into_engine(
            engine,
            |message: &str| tracing::info!(target: "script", "{message}"),
        );
    FuncRegistration::new("warn")
        .with_params_info(["message: &str", "()"])
        .with_comments(["/// Logs `message` at warning level."])
        .register_into_engine(
            engine,
            |message: &str| tracing::warn!(target: "script", "{message}"),
        );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_follow_the_default_type() {
        let ctx = RunContext::new(
            Settings::parse(&["lr=1", "steps=x", "name=5"]).unwrap(),
            0,
            None,
            "t",
        );
        assert_eq!(
            ctx.setting("lr", Dynamic::from_float(0.1))
                .unwrap()
                .as_float(),
            Ok(1.0)
        );
        assert!(ctx.setting("steps", Dynamic::from_int(10)).is_err());
        assert_eq!(
            ctx.setting("name", Dynamic::from("a".to_string()))
                .unwrap()
                .into_string()
                .unwrap(),
            "5"
        );
        assert_eq!(
            ctx.setting("absent", Dynamic::from_int(7))
                .unwrap()
                .as_int(),
            Ok(7)
        );
        assert!(ctx.unread_settings().is_empty());
    }

    #[test]
    fn the_command_line_is_quoted_for_a_shell() {
        let args: Vec<String> = [
            "/opt/x/target/release/drive",
            "run",
            "scripts/walker.rhai",
            "--set",
            "note=a b",
            "--set",
            "q=it's",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            command_line_text(&args),
            "drive run scripts/walker.rhai --set 'note=a b' --set 'q=it'\\''s'"
        );
    }
}
