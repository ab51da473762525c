//! The Slurm executor: one sbatch job array per submission, one array task
//! per unfinished run, through Slurm's own tools (sbatch, squeue, sacct,
//! scontrol). Nothing here schedules.
//!
//! Each array task runs `drive sweep run-task DIR $SLURM_ARRAY_TASK_ID`,
//! which reads the manifest and starts that run's `drive run` (resuming it
//! from its checkpoint, or doing nothing once it finished). Stops:
//! - preemption, `scontrol requeue`, `scancel`: Slurm sends SIGTERM to every
//!   process of the job; the run saves a checkpoint and exits 143. With
//!   `--requeue` a preempted or requeued task starts again and resumes.
//! - the time limit: `--signal=B:USR1@<secs>` sends SIGUSR1 to the batch
//!   step only (the task runner), `<secs>` before the limit; it asks the run
//!   to save and stop (SIGTERM), then requeues its own array task with
//!   `scontrol requeue`, so the run goes on in a new allocation.

use super::manifest::{
    check_run_folder, folder_state, prepare_run_folder, Manifest, RunState, Submission, SweepLock,
};
use super::{run_args, run_command, shell_line, shell_quote, Sweep};
use anyhow::{bail, ensure, Context as _, Result};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The resources and stop handling of a submission.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// `--time`, e.g. `12:00:00` or `2-00:00:00`.
    pub time: Option<String>,
    /// CPUs per task (also the run's libtorch threads).
    pub cpus: usize,
    /// GPUs per task (`--gres=gpu:N`).
    pub gpus: Option<u32>,
    /// `--mem`, e.g. `16G`.
    pub mem: Option<String>,
    /// Seconds before the time limit that the run is told to save and stop.
    pub signal_secs: u32,
    /// `--requeue`, and self-requeue at the time limit.
    pub requeue: bool,
    /// At most this many tasks at once (`--array=...%N`).
    pub max_parallel: Option<usize>,
    /// More `#SBATCH` options, verbatim (`--account=x`, `--qos=y`).
    pub extra: Vec<String>,
}

/// `0-3,5,7-9`: the indices as Slurm's array ranges.
pub fn array_ranges(indices: &[usize]) -> String {
    let mut sorted = indices.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

/// Refuses a value with a control character (a newline above all): in an
/// `#SBATCH` line or a comment it would end the line, and the shell would
/// run the rest as a command. `what` names the option in the error.
fn plain<'a>(what: &str, value: &'a str) -> Result<&'a str> {
    if let Some(c) = value.chars().find(|c| c.is_control()) {
        bail!(
            "{what} {value:?} holds the control character {c:?}, which the sbatch script cannot carry (it would end a line of it)"
        );
    }
    Ok(value)
}

/// Checks every value the sbatch script of `sweep` would carry (see [`plain`]).
fn check_values(sweep: &Sweep, opts: &SlurmOptions, tasks: &[usize], exe: &Path) -> Result<()> {
    let m = &sweep.manifest;
    plain(
        "the sweep folder (--root, --name)",
        &sweep.dir.display().to_string(),
    )?;
    plain("the drive binary's path", &exe.display().to_string())?;
    plain("--name", &m.name)?;
    for (what, v) in [
        ("--partition", &opts.partition),
        ("--time", &opts.time),
        ("--mem", &opts.mem),
    ] {
        if let Some(v) = v {
            plain(what, v)?;
        }
    }
    for e in &opts.extra {
        plain("--sbatch", e)?;
    }
    for &i in tasks {
        let run = &m.runs[i];
        plain("a run folder", &run.dir)?;
        for a in run_args(&sweep.dir, m, run, opts.cpus.max(1)) {
            plain("a run's argument (--set, --grid, the script's path)", &a)?;
        }
    }
    Ok(())
}

/// The sbatch script of a job array over run indices `tasks` of `sweep`;
/// an error when a value holds a control character (see [`plain`]).
pub fn script(sweep: &Sweep, opts: &SlurmOptions, tasks: &[usize], exe: &Path) -> Result<String> {
    check_values(sweep, opts, tasks, exe)?;
    let m = &sweep.manifest;
    let dir = sweep.dir.display().to_string();
    let mut array = array_ranges(tasks);
    if let Some(n) = opts.max_parallel {
        array += &format!("%{n}");
    }
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# drive sweep {}: {} of its {} runs, one array task per run (sweep id {}).\n",
        m.name,
        tasks.len(),
        m.runs.len(),
        m.id
    );
    s += "# Written by `drive sweep --slurm`, which submits it with sbatch.\n";
    let mut option = |o: String| s += &format!("#SBATCH {o}\n");
    option(format!("--job-name=drive-{}", m.name));
    option(format!("--array={array}"));
    option(format!("--output={dir}/slurm/%A_%a.out"));
    option("--open-mode=append".into());
    option("--ntasks=1".into());
    option(format!("--cpus-per-task={}", opts.cpus.max(1)));
    if let Some(p) = &opts.partition {
        option(format!("--partition={p}"));
    }
    if let Some(t) = &opts.time {
        option(format!("--time={t}"));
    }
    if let Some(g) = opts.gpus {
        option(format!("--gres=gpu:{g}"));
    }
    if let Some(mem) = &opts.mem {
        option(format!("--mem={mem}"));
    }
    option(format!("--signal=B:USR1@{}", opts.signal_secs));
    option(
        if opts.requeue {
            "--requeue"
        } else {
            "--no-requeue"
        }
        .into(),
    );
    for e in &opts.extra {
        option(e.clone());
    }
    s += "#\n";
    for &i in tasks {
        let run = &m.runs[i];
        s += &format!("# task {i}: {}\n", run.dir);
    }
    if let Some(&first) = tasks.first() {
        let run = &m.runs[first];
        s += &format!(
            "# Task {first} runs, in a run folder under {dir}:\n#   {}\n",
            shell_line(exe, &run_args(&sweep.dir, m, run, opts.cpus.max(1)))
        );
    }
    s += &format!(
        "# SIGUSR1 {} s before the time limit: the run saves a checkpoint and stops{}.\n",
        opts.signal_secs,
        if opts.requeue {
            ", and the task requeues itself to go on"
        } else {
            ""
        }
    );
    s += &format!(
        "exec {} sweep run-task {} \"$SLURM_ARRAY_TASK_ID\"{}\n",
        shell_quote(&exe.display().to_string()),
        shell_quote(&dir),
        if opts.requeue { " --requeue" } else { "" }
    );
    Ok(s)
}

/// Runs a Slurm tool, its stdout on success, else an error with its stderr.
fn tool(name: &str, args: &[&str]) -> Result<String> {
    let out = Command::new(name).args(args).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!(
                "`{name}` not found: is Slurm installed here (Debian: apt-get install slurm-client)?"
            )
        } else {
            anyhow::anyhow!("running {name}: {e}")
        }
    })?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        bail!(
            "`{name} {}` failed ({}): {}",
            args.join(" "),
            out.status,
            format!("{} {}", stdout.trim(), stderr.trim()).trim()
        );
    }
    Ok(stdout)
}

/// Checks that a Slurm controller answers (`scontrol ping`).
pub fn check_running() -> Result<()> {
    let hint = "is slurmctld running, and does SLURM_CONF (or /etc/slurm/slurm.conf) name it?";
    let out =
        tool("scontrol", &["ping"]).with_context(|| format!("Slurm is not reachable ({hint})"))?;
    ensure!(
        out.contains("is UP"),
        "Slurm is not reachable: `scontrol ping` says {} ({hint})",
        out.trim()
    );
    Ok(())
}

/// The run indices that earlier submissions of `m` still have queued or
/// running (squeue); empty when nothing was submitted.
pub fn active_tasks(m: &Manifest) -> Result<BTreeMap<usize, String>> {
    let mut active = BTreeMap::new();
    if m.slurm.is_empty() {
        return Ok(active);
    }
    let ids: Vec<&str> = m.slurm.iter().map(|s| s.job_id.as_str()).collect();
    let out = tool("squeue", &["-h", "-r", "-j", &ids.join(","), "-o", "%i|%T"])?;
    for line in out.lines() {
        if let Some((job, state)) = line.trim().split_once('|') {
            if let Some(i) = task_of(job) {
                active.insert(i, format!("{state} as {job}"));
            }
        }
    }
    Ok(active)
}

/// Submits the unfinished runs of `sweep` as one job array; with `dry_run`
/// prints the script and writes nothing. Runs that an earlier submission
/// still has queued or running are left to it. Returns the exit status.
pub fn submit(sweep: &mut Sweep, opts: &SlurmOptions, dry_run: bool) -> Result<i32> {
    let exe = std::env::current_exe().context("finding the drive binary")?;
    sweep.print_notes();
    let mut tasks = sweep.unfinished()?;
    if !dry_run && !tasks.is_empty() {
        check_running()?;
        let active = active_tasks(&sweep.manifest)?;
        if !active.is_empty() {
            println!(
                "sweep {}: {} run(s) still queued or running on Slurm, left to their jobs: {}",
                sweep.manifest.name,
                active.len(),
                array_ranges(&active.keys().copied().collect::<Vec<_>>())
            );
            tasks.retain(|i| !active.contains_key(i));
            if tasks.is_empty() {
                return Ok(0);
            }
        }
    }
    if tasks.is_empty() {
        println!(
            "sweep {}: all {} runs are finished; nothing to submit",
            sweep.manifest.name,
            sweep.manifest.runs.len()
        );
        return Ok(0);
    }
    let text = script(sweep, opts, &tasks, &exe)?;
    if dry_run {
        print!("{text}");
        return Ok(0);
    }
    std::fs::create_dir_all(sweep.dir.join("slurm"))
        .with_context(|| format!("creating {}", sweep.dir.join("slurm").display()))?;
    let _lock = SweepLock::take(&sweep.dir)?;
    sweep.materialize()?;
    let path = sweep
        .dir
        .join("slurm")
        .join(format!("submit-{}.sbatch", sweep.manifest.slurm.len() + 1));
    crate::durable::write(&path, text.as_bytes(), crate::durable::Publish::Replace)?;
    let path_text = path.display().to_string();
    let out = tool("sbatch", &["--parsable", &path_text])
        .with_context(|| format!("submitting {path_text}"))?;
    let job_id = out.trim().split(';').next().unwrap_or_default().to_string();
    ensure!(
        !job_id.is_empty() && job_id.chars().all(|c| c.is_ascii_digit()),
        "sbatch --parsable printed `{}`, not a job id",
        out.trim()
    );
    for &i in &tasks {
        sweep.manifest.runs[i].state = RunState::Submitted;
    }
    sweep.manifest.slurm.push(Submission {
        job_id: job_id.clone(),
        tasks: tasks.clone(),
        script: path_text.clone(),
        submitted: crate::clock::utc_stamp(),
    });
    sweep.manifest.save(&sweep.dir)?;
    println!(
        "sweep {}: submitted job array {job_id} ({} task{}: {}) from {path_text}\nwatch it with: drive sweep status {}",
        sweep.manifest.name,
        tasks.len(),
        if tasks.len() == 1 { "" } else { "s" },
        array_ranges(&tasks),
        sweep.dir.display()
    );
    Ok(0)
}

/// What Slurm says about a sweep's array tasks.
#[derive(Debug, Default)]
pub struct SlurmView {
    /// Run index -> (job id of the task, state, reason or exit code).
    pub tasks: BTreeMap<usize, (String, String, String)>,
    /// What could not be asked (Slurm down, no accounting).
    pub notes: Vec<String>,
}

impl SlurmView {
    /// One cell: `RUNNING (job 12_3)`, `PENDING: BeginTime (job 12_3)`, or `-`.
    pub fn describe(&self, index: usize) -> String {
        match self.tasks.get(&index) {
            Some((job, state, extra)) if extra.is_empty() || extra == "None" => {
                format!("{state} (job {job})")
            }
            Some((job, state, extra)) => format!("{state}: {extra} (job {job})"),
            None => "-".into(),
        }
    }
}

/// Asks squeue (queued and running tasks) and sacct (ended ones) about every
/// submission of `m`; what cannot be asked becomes a note.
pub fn query(m: &Manifest) -> SlurmView {
    let mut view = SlurmView::default();
    let ids: Vec<&str> = m.slurm.iter().map(|s| s.job_id.as_str()).collect();
    let ids = ids.join(",");
    match tool(
        "sacct",
        &[
            "-n",
            "-P",
            "-X",
            "-j",
            &ids,
            "--format=JobID,State,ExitCode",
        ],
    ) {
        Ok(out) => {
            for line in out.lines() {
                let f: Vec<&str> = line.split('|').collect();
                if let [job, state, exit, ..] = f[..] {
                    if let Some(i) = task_of(job) {
                        view.tasks.insert(
                            i,
                            (job.to_string(), state.to_string(), format!("exit {exit}")),
                        );
                    }
                }
            }
        }
        Err(e) => view.notes.push(format!(
            "sacct: {}; ended tasks are known from their run folders only",
            first_line(&e)
        )),
    }
    match tool("squeue", &["-h", "-r", "-j", &ids, "-o", "%i|%T|%r"]) {
        Ok(out) => {
            for line in out.lines() {
                let f: Vec<&str> = line.trim().split('|').collect();
                if let [job, state, reason, ..] = f[..] {
                    if let Some(i) = task_of(job) {
                        view.tasks
                            .insert(i, (job.to_string(), state.to_string(), reason.to_string()));
                    }
                }
            }
        }
        Err(e) => view.notes.push(format!("squeue: {}", first_line(&e))),
    }
    view
}

fn first_line(e: &anyhow::Error) -> String {
    format!("{e:#}")
        .lines()
        .next()
        .unwrap_or_default()
        .to_string()
}

/// The array task id of `12_3` (a pending `12_[4-7]` range has none).
fn task_of(job: &str) -> Option<usize> {
    job.split_once('_')?.1.parse().ok()
}

/// Set by SIGUSR1: the time limit is near.
static TIME_LIMIT_NEAR: AtomicBool = AtomicBool::new(false);

extern "C" fn on_usr1(_: libc::c_int) {
    TIME_LIMIT_NEAR.store(true, Ordering::SeqCst);
}

/// `drive sweep run-task DIR INDEX`: what one array task runs. Starts run
/// `index`'s `drive run` and waits for it. SIGTERM/SIGINT are not passed on:
/// Slurm signals every process of the job, the run included. SIGUSR1 (the
/// time limit near) asks the run to save and stop, then, with `requeue`,
/// requeues this array task. Returns the run's exit status.
pub fn run_task(dir: &Path, index: usize, requeue: bool) -> Result<i32> {
    let m = Manifest::open(dir)?;
    let run = m.run(index)?.clone();
    check_run_folder(&m, dir, &run)?;
    let root = prepare_run_folder(&m, dir, &run)?;
    if folder_state(&root)?.is_finished() {
        println!(
            "drive sweep run-task: run {index} ({}) is already finished",
            run.dir
        );
        return Ok(0);
    }
    crate::interrupts::install_interrupt_handler();
    crate::interrupts::set_supervising(true);
    // SAFETY: a handler that only stores to an atomic.
    unsafe {
        libc::signal(
            libc::SIGUSR1,
            on_usr1 as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
    let threads = std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    let exe = std::env::current_exe().context("finding the drive binary")?;
    let restarts = std::env::var("SLURM_RESTART_COUNT").unwrap_or_else(|_| "0".into());
    println!(
        "drive sweep run-task: run {index} ({}), restart {restarts}: {}",
        run.dir,
        shell_line(&exe, &run_args(dir, &m, &run, threads))
    );
    let mut child = run_command(&exe, dir, &m, &run, threads)
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    let mut asked = false;
    let status = loop {
        if TIME_LIMIT_NEAR.load(Ordering::SeqCst) && !asked {
            eprintln!(
                "drive sweep run-task: the time limit is near; asking the run to save and stop"
            );
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            asked = true;
        }
        if let Some(status) = child.try_wait()? {
            break status;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let code = super::exit_code(status);
    let finished = folder_state(&root)?.is_finished();
    println!(
        "drive sweep run-task: run {index} {} (exit {code})",
        if finished { "finished" } else { "stopped" }
    );
    if asked && !finished && requeue {
        let job = match (
            std::env::var("SLURM_ARRAY_JOB_ID"),
            std::env::var("SLURM_ARRAY_TASK_ID"),
        ) {
            (Ok(j), Ok(t)) => format!("{j}_{t}"),
            _ => std::env::var("SLURM_JOB_ID")
                .context("SLURM_JOB_ID is not set (not in a Slurm job?)")?,
        };
        match tool("scontrol", &["requeue", &job]) {
            Ok(_) => {
                println!("drive sweep run-task: requeued {job}; it resumes from its checkpoint")
            }
            Err(e) => eprintln!("drive sweep run-task: could not requeue {job}: {e:#}"),
        }
    }
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_ranges_compress() {
        assert_eq!(array_ranges(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_ranges(&[5, 0, 1, 7, 8, 9]), "0-1,5,7-9");
        assert_eq!(array_ranges(&[4]), "4");
    }

    #[test]
    fn task_ids_parse() {
        assert_eq!(task_of("12_3"), Some(3));
        assert_eq!(task_of("12_[4-7]"), None);
        assert_eq!(task_of("12"), None);
    }
}
