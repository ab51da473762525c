//! The local executor: up to `-j N` runs at a time, each a child `drive run`
//! process of this binary with a budget of libtorch threads, its output in
//! `<run folder>/drive.log`.
//!
//! The children run in their own process groups, so a Ctrl-C at the
//! terminal reaches only the sweep, which passes each signal on, once, to
//! every child: the first makes each save a checkpoint and stop, a second
//! stops them at once. The sweep waits for every child, then reports the
//! state of each run.

use super::manifest::{folder_state, RunState, SweepLock};
use super::{exit_code, last_eval, run_args, run_command, shell_line, Sweep};
use crate::interrupts::{last_signal, signal_count, signal_name};
use anyhow::{bail, Context as _, Result};
use std::collections::VecDeque;
use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// How the local executor runs.
#[derive(Debug, Clone, Copy)]
pub struct LocalOptions {
    /// Runs at a time.
    pub jobs: usize,
    /// libtorch threads per run.
    pub threads: usize,
}

impl LocalOptions {
    /// `jobs` at a time, threads `threads` or else this machine's cores
    /// shared out among them.
    pub fn new(jobs: usize, threads: Option<usize>) -> Self {
        let jobs = jobs.max(1);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        LocalOptions {
            jobs,
            threads: threads.unwrap_or((cores / jobs).max(1)).max(1),
        }
    }
}

struct Active {
    index: usize,
    child: Child,
    started: Instant,
}

/// Whether an exit status says "stopped by a signal" (drive exits 128 + it).
pub fn is_interrupt_exit(code: i32) -> bool {
    code == 128 + libc::SIGINT || code == 128 + libc::SIGTERM || code == 128 + libc::SIGHUP
}

fn short(d: Duration) -> String {
    let s = d.as_secs();
    if s < 60 {
        format!("{s}s")
    } else if s < 3600 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{}h{:02}m", s / 3600, (s / 60) % 60)
    }
}

/// Runs every unfinished run of `sweep`; returns the exit status: 0 when all
/// are finished, 1 when one failed, 128 + the signal when interrupted.
pub fn run(sweep: &mut Sweep, opts: LocalOptions) -> Result<i32> {
    let exe = std::env::current_exe().context("finding the drive binary")?;
    std::fs::create_dir_all(&sweep.dir)
        .with_context(|| format!("creating {}", sweep.dir.display()))?;
    let _lock = SweepLock::take(&sweep.dir)?;
    sweep.print_notes();
    // Never two processes on one run folder: not while Slurm has its runs.
    if !sweep.manifest.slurm.is_empty() {
        match super::slurm::active_tasks(&sweep.manifest) {
            Ok(active) if !active.is_empty() => {
                let list: Vec<String> = active
                    .iter()
                    .map(|(i, what)| format!("{} ({what})", sweep.manifest.runs[*i].dir))
                    .collect();
                bail!(
                    "sweep {} has runs queued or running on Slurm: {}; wait for them or scancel them before running it here",
                    sweep.manifest.name,
                    list.join(", ")
                );
            }
            Ok(_) => {}
            Err(e) => eprintln!(
                "drive sweep: warning: cannot ask Slurm about this sweep's jobs ({e:#}); make sure none is running"
            ),
        }
    }
    sweep.materialize()?;
    crate::interrupts::install_interrupt_handler();
    crate::interrupts::set_supervising(true);

    let mut queue = VecDeque::new();
    for i in 0..sweep.manifest.runs.len() {
        let root = sweep.run_dir(&sweep.manifest.runs[i]);
        let run = &mut sweep.manifest.runs[i];
        if folder_state(&root)?.is_finished() {
            run.state = RunState::Finished;
        } else {
            run.state = RunState::Pending;
            queue.push_back(i);
        }
    }
    let total = sweep.manifest.runs.len();
    println!(
        "sweep {}: {total} run{}, {} finished, {} to run ({} at a time, {} thread{} each); logs in each run folder's drive.log",
        sweep.manifest.name,
        if total == 1 { "" } else { "s" },
        total - queue.len(),
        queue.len(),
        opts.jobs,
        opts.threads,
        if opts.threads == 1 { "" } else { "s" }
    );
    sweep.manifest.save(&sweep.dir)?;

    let mut running: Vec<Active> = Vec::new();
    let mut forwarded = signal_count();
    let start_signals = forwarded;
    loop {
        let signals = signal_count();
        if signals > forwarded {
            let signal = last_signal();
            if forwarded == start_signals {
                eprintln!(
                    "drive sweep: {} received; asking {} run(s) to save a checkpoint and stop (again to stop them at once)",
                    signal_name(signal),
                    running.len()
                );
            } else {
                eprintln!(
                    "drive sweep: {} again; passing it on to {} run(s)",
                    signal_name(signal),
                    running.len()
                );
            }
            for a in &running {
                // SAFETY: kill(2) on our own child's pid.
                unsafe { libc::kill(a.child.id() as libc::pid_t, signal) };
            }
            forwarded = signals;
        }
        let stopping = signals > start_signals;
        while !stopping && running.len() < opts.jobs {
            let Some(i) = queue.pop_front() else { break };
            match start(sweep, &exe, i, opts.threads) {
                Ok(child) => {
                    let run = &mut sweep.manifest.runs[i];
                    run.state = RunState::Running;
                    run.attempts += 1;
                    println!("[{}/{total}] started {}", i + 1, run.dir);
                    running.push(Active {
                        index: i,
                        child,
                        started: Instant::now(),
                    });
                }
                Err(e) => {
                    let run = &mut sweep.manifest.runs[i];
                    run.state = RunState::Failed;
                    eprintln!("[{}/{total}] {} could not start: {e:#}", i + 1, run.dir);
                }
            }
            sweep.manifest.save(&sweep.dir)?;
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut k = 0;
        while k < running.len() {
            let Some(status) = running[k].child.try_wait()? else {
                k += 1;
                continue;
            };
            let a = running.swap_remove(k);
            let code = exit_code(status);
            let root = sweep.run_dir(&sweep.manifest.runs[a.index]);
            let finished = folder_state(&root)?.is_finished();
            let run = &mut sweep.manifest.runs[a.index];
            run.exit = Some(code);
            run.state = if finished {
                RunState::Finished
            } else if is_interrupt_exit(code) {
                RunState::Interrupted
            } else {
                RunState::Failed
            };
            let eval = last_eval(&root).map_or(String::new(), |v| format!(", last eval {v:.1}"));
            let what = match run.state {
                RunState::Finished => "finished",
                RunState::Interrupted => "interrupted (saved)",
                _ => "failed",
            };
            println!(
                "[{}/{total}] {} {what} after {}{eval} (exit {code})",
                a.index + 1,
                run.dir,
                short(a.started.elapsed())
            );
            if run.state == RunState::Failed {
                // The error itself, so a failed run needs no digging.
                let log = root.join("drive.log");
                let text = std::fs::read_to_string(&log).unwrap_or_default();
                let lines: Vec<&str> = text.lines().collect();
                for line in &lines[lines.len().saturating_sub(8)..] {
                    println!("    | {line}");
                }
                println!("    (all of it in {})", log.display());
            }
            sweep.manifest.save(&sweep.dir)?;
        }
    }

    let counts = |s: RunState| sweep.manifest.runs.iter().filter(|r| r.state == s).count();
    let (done, stopped, bad, pending) = (
        counts(RunState::Finished),
        counts(RunState::Interrupted),
        counts(RunState::Failed),
        counts(RunState::Pending),
    );
    println!(
        "sweep {}: {done} finished, {stopped} interrupted, {bad} failed, {pending} not started (of {total})",
        sweep.manifest.name
    );
    if done < total {
        for run in &sweep.manifest.runs {
            if run.state != RunState::Finished {
                let root = sweep.run_dir(run);
                println!(
                    "  {:<11} {} ({})",
                    run.state.as_str(),
                    run.dir,
                    folder_state(&root)?
                );
            }
        }
        println!(
            "rerun the same command to go on: finished runs are skipped, the others resume from their checkpoints"
        );
    }
    Ok(if signal_count() > start_signals {
        crate::interrupts::interrupt_exit_code()
    } else if bad > 0 {
        1
    } else {
        0
    })
}

/// Starts run `i`'s process, its output appended to `<run>/drive.log`.
fn start(sweep: &Sweep, exe: &std::path::Path, i: usize, threads: usize) -> Result<Child> {
    let run = &sweep.manifest.runs[i];
    let root = sweep.run_dir(run);
    let log_path = root.join("drive.log");
    let mut log = crate::beneath::open_nofollow(
        &log_path,
        std::fs::OpenOptions::new().create(true).append(true),
    )?;
    writeln!(
        log,
        "=== drive sweep {} (attempt {}): {}",
        crate::clock::utc_stamp(),
        run.attempts + 1,
        shell_line(exe, &run_args(&sweep.dir, &sweep.manifest, run, threads))
    )?;
    let err = log.try_clone()?;
    let mut command = run_command(exe, &sweep.dir, &sweep.manifest, run, threads);
    command
        .stdin(Stdio::null())
        .stdout(Stdio::from(log))
        .stderr(Stdio::from(err))
        // Its own process group: a terminal's Ctrl-C reaches the sweep only,
        // which passes it on exactly once.
        .process_group(0);
    if let Some(bound) = &sweep.bound {
        // A run of a script's sweep() may do at most what that script may.
        command.env(&bound.var, &bound.value);
    }
    command
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))
}
