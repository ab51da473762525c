//! Checking a sweep's settings before any run starts: the script runs in
//! this process, with a run's `--set` values, up to the point where it asks
//! for its run folder (`run_dir()`, which `train::run` calls once its config
//! is built). Every key the script read on the way is known; a key it never
//! read is a typo, an error before anything is launched or written.
//!
//! [`ScriptProbe`] is the [`SettingsProbe`] that `drive sweep` and a
//! script's `sweep()` give to `sweep::plan`: the sweep layer sits below the
//! runtime and never builds one itself.

use crate::runtime::{Limits, Output, Runtime, RuntimeOptions};
use crate::script::permissions::Permissions;
use crate::settings::Settings;
use crate::sweep::SettingsProbe;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

/// Runs a sweep's script up to its run folder, in the sandbox each run
/// would get.
#[derive(Debug, Clone, Default)]
pub struct ScriptProbe {
    /// The most the runs may do (a script's `sweep()` passes its own
    /// permissions); `None`: `drive run`'s defaults.
    pub bound: Option<Permissions>,
}

impl SettingsProbe for ScriptProbe {
    fn check(&self, script: &Path, settings: &[String], seed: u64, what: &str) -> Result<()> {
        let permissions = permissions(script, settings, self.bound.as_ref())?;
        check_settings(script, settings, seed, what, permissions)
    }
}

/// Operations a probe may take before `run_dir()` (config building takes a
/// few thousand).
const PROBE_OPERATIONS: u64 = 20_000_000;

/// What a run of `script` with `settings` may touch: `drive run`'s
/// defaults, cut down to `bound` when the sweep was started by a script.
fn permissions(
    script: &Path,
    settings: &[String],
    bound: Option<&Permissions>,
) -> Result<Permissions> {
    let settings = Settings::parse(settings)?;
    let own = crate::script::permissions::for_script(Some(script), None, &settings, &[], &[]);
    Ok(match bound {
        Some(b) => own.bounded_by(b),
        None => own,
    })
}

/// Runs `script` with `settings` and `seed` up to its `run_dir()`; errors
/// name the run (`what`) and the unknown keys, or quote the script's error.
fn check_settings(
    script: &Path,
    settings: &[String],
    seed: u64,
    what: &str,
    permissions: Permissions,
) -> Result<()> {
    let file: PathBuf = script.to_path_buf();
    let items = settings.to_vec();
    let outcome = crate::runtime::with_large_stack(move || -> Result<Vec<String>, String> {
        let settings = Settings::parse(&items).map_err(|e| format!("{e:#}"))?;
        let rt = Runtime::new(RuntimeOptions {
            limits: Limits {
                max_operations: PROBE_OPERATIONS,
                ..Limits::default()
            },
            settings,
            seed,
            run_dir: None,
            script_stem: Some("probe".into()),
            output: Output::Capture(Default::default()),
            stdlib_dir: None,
            // The run's own sandbox: what the script does before run_dir()
            // runs here, in this process.
            permissions: Some(permissions),
        });
        rt.context().start_probe();
        let ast = rt.compile_file(&file).map_err(|e| e.to_string())?;
        let result = rt.eval_ast(&mut rt.settings_scope(), &ast);
        if !rt.context().probe_reached() {
            return Err(match result {
                Err(e) => format!("{e}"),
                Ok(_) => "the script finished without asking for its run folder (run_dir()); a sweep's script must train into its --run-dir, as train::run does".into(),
            });
        }
        Ok(rt.context().unread_settings())
    });
    match outcome {
        Err(report) => bail!(
            "checking the settings of run {what} with {}: the script stopped before its run folder opened:\n{report}",
            script_name(script)
        ),
        Ok(unread) if !unread.is_empty() => {
            let keys = unread
                .iter()
                .map(|k| format!("`{k}`"))
                .collect::<Vec<_>>()
                .join(", ");
            bail!(
                "unknown key{} {keys}: {} never reads {} (run {what}); check the spelling (e.g. `agent.horizon`, see train::defaults() in stdlib/train.rhai)",
                if unread.len() == 1 { "" } else { "s" },
                script_name(script),
                if unread.len() == 1 { "it" } else { "them" }
            )
        }
        Ok(_) => Ok(()),
    }
}

fn script_name(script: &Path) -> String {
    script.display().to_string()
}
