//! The `drive` command line: a thin front end over [`crate::runtime`].
//!
//! ```text
//! drive run SCRIPT [--set k=v]... [--seed N] [--device cpu|cuda|auto] [--run-dir DIR]
//!                  [--allow-read DIR]... [--allow-write DIR]... [--allow-all]
//! drive repl [--script FILE]
//! drive check SCRIPT
//! drive doc [--json] [FILTER]
//! drive bench WHAT [ARGS]...
//! drive sweep SCRIPT [--grid k=v1,v2]... [--seeds 0..5] [-j N | --slurm ...]
//! drive sweep status DIR
//! drive report DIR... [--at STEP] [--by KEY] [--out DIR]
//! drive --version
//! ```
//!
//! Exit status: 0 on success, 1 for a script error (reported with
//! file:line:col and the source line), 2 for bad command-line input, after
//! an interrupt 128 + the signal's number: 130 for SIGINT (Ctrl-C), 143 for
//! SIGTERM, also when the script saved and stopped on its own, and 70 for
//! an internal error (a panic: a bug in drive, reported as such instead of
//! a crash).

use crate::runtime::{Limits, Runtime, RuntimeOptions};
use crate::script::permissions::{self, Permissions};
use crate::settings::Settings;
use anyhow::Context as _;
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};

/// drive: a scriptable runtime for DRIVE (distributional model-based RL).
#[derive(Parser, Debug)]
#[command(
    name = "drive",
    disable_version_flag = true,
    arg_required_else_help = true
)]
pub struct Cli {
    /// Print the version, the libtorch and MuJoCo versions, and the devices found.
    #[arg(short = 'V', long)]
    pub version: bool,
    /// More log output (-v debug, -vv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Option<Command>,
}

// Parsed once per process: the size of a variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a script.
    Run {
        /// The script file (.rhai).
        script: PathBuf,
        #[command(flatten)]
        opts: ScriptOpts,
    },
    /// An interactive session (reads piped stdin line by line too).
    Repl {
        /// Load this file into the session first.
        #[arg(long)]
        script: Option<PathBuf>,
        #[command(flatten)]
        opts: ScriptOpts,
    },
    /// Compile a script and the modules it imports, without running them.
    Check {
        /// The script file (.rhai).
        script: PathBuf,
        #[command(flatten)]
        opts: ScriptOpts,
    },
    /// Print the script API reference, generated from the registrations.
    Doc {
        /// The raw registration metadata as JSON.
        #[arg(long)]
        json: bool,
        /// Keep only functions and types whose name contains this.
        filter: Option<String>,
    },
    /// Run a benchmark (`drive bench env ...`, `drive bench learner ...`).
    Bench {
        /// Which benchmark.
        what: String,
        /// Its arguments.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Many runs of a script: a grid of settings times seeds, here (-j N) or on Slurm.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        #[command(flatten)]
        args: SweepArgs,
    },
    /// Tables and learning curves of one or more sweeps (from their metrics.jsonl).
    Report(ReportArgs),
}

/// `drive sweep status` and the array task runner.
#[derive(Subcommand, Debug)]
pub enum SweepAction {
    /// Every run of a sweep: its folder's state, and what squeue/sacct say.
    Status {
        /// The sweep folder (runs/<name>).
        dir: PathBuf,
    },
    /// One Slurm array task: run INDEX of the sweep in DIR (the sbatch script calls it).
    #[command(hide = true)]
    RunTask {
        dir: PathBuf,
        index: usize,
        /// Requeue this task after a stop at the time limit (SIGUSR1).
        #[arg(long)]
        requeue: bool,
    },
}

/// `drive sweep SCRIPT ...`.
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    /// The script every run runs (.rhai; it must train with train::run).
    #[arg(required = true)]
    pub script: Option<PathBuf>,
    /// A grid key and its values, `key=v1,v2,...` (repeat for more keys).
    #[arg(long = "grid", value_name = "KEY=V1,V2")]
    pub grid: Vec<String>,
    /// A setting every run gets, `key=value`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The seeds: a range `A..B` (A to B-1) or a list `0,3,7`.
    #[arg(long, default_value = "0")]
    pub seeds: String,
    /// The sweep's name: its folder is ROOT/NAME (default: the script's stem).
    #[arg(long)]
    pub name: Option<String>,
    /// The folder sweeps go in.
    #[arg(long, default_value = "runs")]
    pub root: PathBuf,
    /// Where each run's tensors go: cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Runs at a time (local executor).
    #[arg(short = 'j', long, default_value_t = 1)]
    pub jobs: usize,
    /// libtorch threads per run (local; default: the cores shared among -j runs).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Submit to Slurm as one job array instead of running here.
    #[arg(long)]
    pub slurm: bool,
    /// Print the sbatch script and submit nothing (with --slurm).
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
    /// Slurm partition.
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// Slurm time limit per task, e.g. 12:00:00.
    #[arg(long, requires = "slurm")]
    pub time: Option<String>,
    /// CPUs per task (also each run's libtorch threads).
    #[arg(long, default_value_t = 1)]
    pub cpus: usize,
    /// GPUs per task.
    #[arg(long, requires = "slurm")]
    pub gpus: Option<u32>,
    /// Memory per task, e.g. 16G.
    #[arg(long, requires = "slurm")]
    pub mem: Option<String>,
    /// Seconds before the time limit that a run saves and stops, then requeues.
    #[arg(long, default_value_t = 300)]
    pub signal_secs: u32,
    /// Do not requeue (neither on preemption nor at the time limit).
    #[arg(long)]
    pub no_requeue: bool,
    /// At most this many array tasks at once.
    #[arg(long, requires = "slurm")]
    pub max_parallel: Option<usize>,
    /// Another #SBATCH option, verbatim (e.g. --sbatch=--account=lab).
    #[arg(
        long = "sbatch",
        value_name = "OPTION",
        allow_hyphen_values = true,
        requires = "slurm"
    )]
    pub sbatch: Vec<String>,
}

/// `drive report DIR...`.
#[derive(Args, Debug, Clone)]
pub struct ReportArgs {
    /// Sweep folders (or any folders holding run folders), side by side as methods;
    /// LABEL=DIR names a folder's method (folders of one label are one method).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The env step of the table's eval return (default: each run's last eval).
    #[arg(long)]
    pub at: Option<u64>,
    /// A grid key that names the methods within a sweep (e.g. agent.branching).
    #[arg(long)]
    pub by: Option<String>,
    /// The settings key that names the task.
    #[arg(long, default_value = "task")]
    pub task_key: String,
    /// The metric of eval records.
    #[arg(long, default_value = "eval_return")]
    pub metric: String,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 10000)]
    pub resamples: usize,
    /// The bootstrap's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the report goes (default: DIR/report for the first DIR).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What shapes the engine for run, repl and check.
#[derive(Args, Debug, Clone, Default)]
pub struct ScriptOpts {
    /// A setting for the script, `key=value` (typed: bool, int, float, else
    /// string). Read with `setting("key", default)`; a key that is a valid
    /// name is also the constant `key`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The run's seed (libtorch and `random()`), at most 2^63 - 1 (seeds are
    /// signed 64-bit ints in libtorch and the scripts).
    #[arg(long, default_value_t = 0,
          value_parser = clap::value_parser!(u64).range(..=crate::sweep::spec::MAX_SEED))]
    pub seed: u64,
    /// Where new tensors go: cpu, cuda, cuda:N or auto (CUDA when available).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// The run's output folder (default runs/<script>/<utc time>).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Module override folder, searched before the embedded stdlib (also DRIVE_STDLIB).
    #[arg(long, value_name = "DIR")]
    pub stdlib: Option<PathBuf>,
    /// Stop the script after this many operations (0 = no limit).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub max_operations: u64,
    /// Deepest nesting of function calls (at most what the script thread's
    /// stack holds, see `runtime::MAX_CALL_DEPTH`).
    #[arg(long, default_value_t = Limits::default().max_call_depth, value_name = "N")]
    pub max_call_depth: usize,
    /// libtorch CPU threads (0: libtorch's default). A script that sets its own
    /// (train.rhai's `threads` setting) overrides it.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub threads: usize,
    /// Most elements one tensor made by a script may have (0 = no limit);
    /// a bigger one is an error naming the function and the shape.
    #[arg(long, default_value_t = Limits::default().max_tensor_elements, value_name = "N")]
    pub max_tensor_elements: u64,
    /// Let the script read DIR (a folder or a file) and what is below it.
    /// By default it reads only its own folder, the module folder, its run
    /// folder and the paths given as --set values.
    #[arg(long, value_name = "DIR")]
    pub allow_read: Vec<PathBuf>,
    /// Let the script write (and read) inside DIR. By default it writes
    /// only inside its run folder.
    #[arg(long, value_name = "DIR")]
    pub allow_write: Vec<PathBuf>,
    /// Let the script read and write any file.
    #[arg(long)]
    pub allow_all: bool,
}

impl ScriptOpts {
    /// Checks the options and applies the device and seed (process-wide).
    pub fn prepare(&self) -> anyhow::Result<()> {
        Settings::parse(&self.set)?;
        check_call_depth(self.max_call_depth)?;
        if self.threads > 0 {
            check_threads("--threads", self.threads)?;
        }
        let device = crate::device::parse_device(&self.device).context("--device")?;
        crate::device::set_default_device(device);
        crate::device::set_seed(self.seed);
        if self.threads > 0 {
            tch::set_num_threads(self.threads as i32);
        }
        tracing::debug!(
            "device {}, seed {}",
            crate::device::device_name(device),
            self.seed
        );
        Ok(())
    }

    /// The runtime options (built on the script thread: they are not `Send`).
    pub fn runtime_options(&self, script: Option<&Path>) -> anyhow::Result<RuntimeOptions> {
        let settings = Settings::parse(&self.set)?;
        let permissions = self.permissions(script, &settings);
        Ok(RuntimeOptions {
            limits: Limits {
                max_operations: self.max_operations,
                max_call_depth: self.max_call_depth,
                max_tensor_elements: self.max_tensor_elements,
                ..Limits::default()
            },
            stdlib_dir: self.stdlib.clone(),
            settings,
            seed: self.seed,
            run_dir: self.run_dir.clone(),
            script_stem: script
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned()),
            output: Default::default(),
            permissions: Some(permissions),
        })
    }

    /// What the script may read and write (see `script::permissions`): its
    /// run folder (the policy adds it), its own folder (the current one for
    /// a REPL without a script), the module folder, every `--set` value that
    /// names an existing path, and the `--allow-*` paths.
    /// A run started by a script's `sweep()` gets at most the permissions
    /// that script had, which it passes in [`permissions::PARENT_ENV`].
    pub fn permissions(&self, script: Option<&Path>, settings: &Settings) -> Permissions {
        let own = if self.allow_all {
            Permissions::all()
        } else {
            permissions::for_script(
                script,
                self.stdlib.clone(),
                settings,
                &self.allow_read,
                &self.allow_write,
            )
        };
        match permissions::parent_bound() {
            Some(parent) => own.bounded_by(&parent),
            None => own,
        }
    }
}

/// The most libtorch threads drive asks for, as `set_torch_threads`
/// allows: more would exhaust the machine's threads (and overflow an i32).
pub const MAX_THREADS: usize = 1024;

/// Refuses a thread count outside 1..=[`MAX_THREADS`], naming the flag.
fn check_threads(flag: &str, n: usize) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=MAX_THREADS).contains(&n),
        "{flag} {n}: expected 1..={MAX_THREADS} threads"
    );
    Ok(())
}

/// Refuses a call depth the script thread's stack cannot hold: deeper
/// recursion would overflow the native stack (an abort) before Rhai's limit.
fn check_call_depth(depth: usize) -> anyhow::Result<()> {
    let max = crate::runtime::MAX_CALL_DEPTH;
    anyhow::ensure!(
        depth <= max,
        "--max-call-depth {depth} is deeper than the script thread's stack holds (at most {max})"
    );
    Ok(())
}

/// Sets up logging to stderr: RUST_LOG if set, else info (-v debug, -vv trace).
pub fn init_logging(verbose: u8) {
    use tracing_subscriber::EnvFilter;
    let default = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    // Colours only on a terminal: a sweep's drive.log stays plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr)
        .with_target(verbose > 0)
        .try_init();
}

/// The `--version` text.
pub fn version_text() -> String {
    format!(
        "drive {}\nlibtorch {}\nMuJoCo {}\ndevices: {}\n",
        env!("CARGO_PKG_VERSION"),
        crate::device::libtorch_version(),
        crate::device::mujoco_version(),
        crate::device::devices_found()
    )
}

/// Parses the command line, runs it, and returns the exit status.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    init_logging(cli.verbose);
    if cli.version {
        print!("{}", version_text());
        return 0;
    }
    let Some(command) = cli.command else {
        eprintln!("drive: no command given (see drive --help)");
        return 2;
    };
    match dispatch(command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    }
}

/// Builds the script runtime for `script` from `opts` on a large stack and
/// hands it to `body`, whose value is the exit status; bad options exit 2.
fn with_runtime(
    opts: ScriptOpts,
    script: std::path::PathBuf,
    body: impl FnOnce(Runtime, &std::path::Path) -> i32 + Send + 'static,
) -> anyhow::Result<i32> {
    opts.prepare()?;
    Ok(crate::runtime::with_large_stack(move || {
        match opts.runtime_options(Some(&script)) {
            Ok(options) => {
                let run = std::panic::AssertUnwindSafe(|| body(Runtime::new(options), &script));
                std::panic::catch_unwind(run).unwrap_or_else(|panic| {
                    eprintln!("error: {}", crate::runtime::internal_error(&panic));
                    crate::runtime::EXIT_INTERNAL_ERROR
                })
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                2
            }
        }
    }))
}

/// Runs one command; `Err` is a usage problem (exit 2), script errors come
/// back as their exit status.
fn dispatch(command: Command) -> anyhow::Result<i32> {
    match command {
        Command::Run { script, opts } => with_runtime(opts, script, |rt, script| {
            let started = std::time::Instant::now();
            let result = rt.run_file(script);
            tracing::debug!("{} finished in {:.1?}", script.display(), started.elapsed());
            match result {
                // A script that saved and stopped on an interrupt did not finish.
                Ok(_) if crate::interrupts::interrupted() => {
                    crate::interrupts::interrupt_exit_code()
                }
                Ok(_) => 0,
                Err(e) => {
                    eprintln!("{e}");
                    e.exit_code()
                }
            }
        }),
        Command::Check { script, opts } => {
            with_runtime(opts, script, |rt, script| match rt.check_file(script) {
                Ok(files) => {
                    println!(
                        "ok: {} ({} file{} compiled)",
                        script.display(),
                        files.len(),
                        if files.len() == 1 { "" } else { "s" }
                    );
                    0
                }
                Err(e) => {
                    eprintln!("{e}");
                    e.exit_code()
                }
            })
        }
        Command::Repl { script, opts } => {
            opts.prepare()?;
            let file = script.clone();
            crate::repl::run(move || opts.runtime_options(file.as_deref()), script)
        }
        Command::Doc { json, filter } => {
            let rt = Runtime::new(RuntimeOptions::default());
            if json {
                println!("{}", doc_json(rt.engine(), filter.as_deref())?);
            } else {
                print!(
                    "{}",
                    crate::script::docs::markdown(rt.engine(), filter.as_deref())
                );
            }
            Ok(0)
        }
        Command::Bench { what, args } => {
            crate::bench::run(&what, &args)?;
            Ok(0)
        }
        Command::Sweep { action, args } => sweep(action, args),
        Command::Report(args) => {
            let out = crate::report::run(&crate::report::ReportOptions {
                dirs: args.dirs,
                at: args.at,
                by: args.by,
                task_key: args.task_key,
                metric: args.metric,
                resamples: args.resamples,
                seed: args.seed,
                out: args.out,
            })?;
            print!("{}", out.markdown);
            println!("report written to {}", out.dir.display());
            Ok(0)
        }
    }
}

/// `drive sweep ...`: plan the sweep, then run it here or submit it.
fn sweep(action: Option<SweepAction>, args: SweepArgs) -> anyhow::Result<i32> {
    use crate::sweep::{local, slurm};
    match action {
        Some(SweepAction::Status { dir }) => {
            print!("{}", crate::sweep::status(&dir)?);
            return Ok(0);
        }
        Some(SweepAction::RunTask {
            dir,
            index,
            requeue,
        }) => return slurm::run_task(&dir, index, requeue),
        None => {}
    }
    let script = args.script.context("drive sweep: no script given")?;
    anyhow::ensure!(
        args.jobs >= 1,
        "-j {}: a sweep runs at least one run at a time (-j 1 or more)",
        args.jobs
    );
    check_threads("--threads", args.threads.unwrap_or(1))?;
    check_threads("--cpus", args.cpus)?;
    let grid = args
        .grid
        .iter()
        .map(|g| crate::sweep::GridAxis::parse(g))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut sweep = crate::sweep::plan(
        &crate::sweep::Request {
            script,
            name: args.name,
            root: args.root,
            set: args.set,
            grid,
            seeds: args.seeds,
            device: args.device,
            bound: None,
        },
        &crate::runtime::probe::ScriptProbe::default(),
    )?;
    if args.slurm {
        let opts = slurm::SlurmOptions {
            partition: args.partition,
            time: args.time,
            cpus: args.cpus,
            gpus: args.gpus,
            mem: args.mem,
            signal_secs: args.signal_secs,
            requeue: !args.no_requeue,
            max_parallel: args.max_parallel,
            extra: args.sbatch,
        };
        slurm::submit(&mut sweep, &opts, args.dry_run)
    } else {
        local::run(
            &mut sweep,
            local::LocalOptions::new(args.jobs, args.threads),
        )
    }
}

/// The metadata JSON, keeping only functions whose name contains `filter`.
fn doc_json(engine: &rhai::Engine, filter: Option<&str>) -> anyhow::Result<String> {
    let text = crate::script::docs::json(engine);
    let Some(filter) = filter else {
        return Ok(text);
    };
    let mut value: serde_json::Value = serde_json::from_str(&text)?;
    if let Some(functions) = value.get_mut("functions").and_then(|f| f.as_array_mut()) {
        functions.retain(|f| f["name"].as_str().is_some_and(|n| n.contains(filter)));
    }
    if let Some(types) = value.get_mut("customTypes").and_then(|f| f.as_array_mut()) {
        types.retain(|t| {
            t["displayName"]
                .as_str()
                .is_some_and(|n| n.contains(filter))
        });
    }
    Ok(serde_json::to_string_pretty(&value)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_run_with_settings() {
        let cli = Cli::try_parse_from([
            "drive",
            "run",
            "a.rhai",
            "--set",
            "lr=1e-3",
            "--set",
            "task=walker-walk",
            "--seed",
            "7",
            "--device",
            "cpu",
            "-v",
        ])
        .unwrap();
        assert_eq!(cli.verbose, 1);
        let Some(Command::Run { script, opts }) = cli.command else {
            panic!("not run")
        };
        assert_eq!(script, PathBuf::from("a.rhai"));
        assert_eq!(opts.set, ["lr=1e-3", "task=walker-walk"]);
        assert_eq!(opts.seed, 7);
    }

    #[test]
    fn bench_takes_trailing_args() {
        let cli =
            Cli::try_parse_from(["drive", "bench", "env", "--steps", "10", "walker"]).unwrap();
        let Some(Command::Bench { what, args }) = cli.command else {
            panic!("not bench")
        };
        assert_eq!(what, "env");
        assert_eq!(args, ["--steps", "10", "walker"]);
    }

    #[test]
    fn bad_settings_are_usage_errors() {
        let opts = ScriptOpts {
            set: vec!["novalue".into()],
            device: "cpu".into(),
            ..Default::default()
        };
        assert!(opts.prepare().is_err());
        assert!(opts.runtime_options(None).is_err());
    }

    #[test]
    fn call_depth_is_capped_by_the_stack() {
        let cli = Cli::try_parse_from(["drive", "run", "a.rhai", "--max-call-depth", "100000000"])
            .unwrap();
        let Some(Command::Run { opts, .. }) = cli.command else {
            panic!("not run")
        };
        let err = format!("{:#}", opts.prepare().unwrap_err());
        assert!(
            err.contains("--max-call-depth 100000000 is deeper"),
            "{err}"
        );
        assert!(check_call_depth(crate::runtime::MAX_CALL_DEPTH).is_ok());
    }
}
