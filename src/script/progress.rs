//! Progress reporting that scripts drive:
//!
//! ```rhai
//! let p = progress(1000, "train");
//! for i in 0..1000 { p.inc(1); p.set_message(`loss ${loss}`); }
//! p.finish();
//! ```
//!
//! On a terminal (stderr) it is an indicatif bar. Otherwise it stays off
//! stdout and writes a plain line to stderr at most every
//! `DRIVE_PROGRESS_INTERVAL` seconds (default 10) and once at the end, so
//! logs of batch jobs stay readable.
//!
//! `progress(total, label, #{counts: false})` shows only the bar, the
//! elapsed time and the message: a caller whose work is not paced by its
//! counter (training: fast random prefill, then long update phases between
//! episodes) writes its own step count and ETA into the message, so that a
//! user sees one of each and no rate that stops while updates run.

use rhai::plugin::*;
use rhai::CustomType;
use std::cell::RefCell;
use std::io::IsTerminal;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// A progress bar (on a terminal) or periodic log lines (otherwise), made by `progress(total, label)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Progress")]
pub struct Progress(#[rhai_type(skip)] Rc<RefCell<State>>);

struct State {
    label: String,
    total: u64,
    position: u64,
    message: String,
    started: Instant,
    finished: bool,
    /// Show the position, rate and ETA (else only the bar, time and message).
    counts: bool,
    display: Display,
}

enum Display {
    Bar(indicatif::ProgressBar),
    Lines { every: Duration, last: Instant },
}

impl Progress {
    /// A progress counter towards `total` (0 means unknown).
    pub fn new(total: u64, label: &str) -> Self {
        Self::with_counts(total, label, true)
    }

    /// [`Progress::new`]; with `counts` false the display leaves out the
    /// position, the rate and the ETA (the message carries its own).
    pub fn with_counts(total: u64, label: &str, counts: bool) -> Self {
        let display = if std::io::stderr().is_terminal()
            && std::env::var_os("DRIVE_PROGRESS_PLAIN").is_none()
        {
            let bar = if total > 0 {
                indicatif::ProgressBar::new(total)
            } else {
                indicatif::ProgressBar::new_spinner()
            };
            let template = match (total > 0, counts) {
                (true, true) => {
                    "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}, eta {eta}) {msg}"
                }
                (false, true) => "{prefix} [{elapsed_precise}] {spinner} {pos} ({per_sec}) {msg}",
                (true, false) => "{prefix} [{elapsed_precise}] {bar:30} {percent}% | {msg}",
                (false, false) => "{prefix} [{elapsed_precise}] {spinner} | {msg}",
            };
            if let Ok(style) = indicatif::ProgressStyle::with_template(template) {
                bar.set_style(style);
            }
            bar.set_prefix(label.to_string());
            // Redraw (elapsed time, spinner) while a long step runs between updates.
            bar.enable_steady_tick(Duration::from_secs(1));
            Display::Bar(bar)
        } else {
            let secs = std::env::var("DRIVE_PROGRESS_INTERVAL")
                .ok()
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|s| s.is_finite() && *s >= 0.0)
                .unwrap_or(10.0);
            Display::Lines {
                every: Duration::from_secs_f64(secs),
                last: Instant::now(),
            }
        };
        Progress(Rc::new(RefCell::new(State {
            label: label.to_string(),
            total,
            position: 0,
            message: String::new(),
            started: Instant::now(),
            finished: false,
            counts,
            display,
        })))
    }

    fn update(&self, change: impl FnOnce(&mut State)) {
        let mut state = self.0.borrow_mut();
        change(&mut state);
        let line = state.line();
        let (position, message) = (state.position, state.message.clone());
        match &mut state.display {
            Display::Bar(bar) => {
                bar.set_position(position);
                bar.set_message(message);
            }
            Display::Lines { every, last } => {
                if last.elapsed() >= *every {
                    *last = Instant::now();
                    eprintln!("{line}");
                }
            }
        }
    }

    /// Marks the work done and prints the final line.
    pub fn finish(&self) {
        let mut state = self.0.borrow_mut();
        if state.finished {
            return;
        }
        state.finished = true;
        let line = state.line();
        match &state.display {
            Display::Bar(bar) => bar.finish(),
            Display::Lines { .. } => eprintln!("{line} done"),
        }
    }
}

impl State {
    /// `train 500/1000 (50%) 120.5/s 4s eta 4s | loss 0.3`, or without the
    /// counts `train [0:00:04] 50% | loss 0.3`.
    fn line(&self) -> String {
        let secs = self.started.elapsed().as_secs_f64();
        let rate = if secs > 0.0 {
            self.position as f64 / secs
        } else {
            0.0
        };
        let pct = 100.0 * self.position as f64 / self.total.max(1) as f64;
        let mut line = if !self.counts {
            let s = secs as u64;
            let clock = format!("[{}:{:02}:{:02}]", s / 3600, s / 60 % 60, s % 60);
            if self.total > 0 {
                format!("{} {clock} {pct:.0}%", self.label)
            } else {
                format!("{} {clock}", self.label)
            }
        } else if self.total > 0 {
            let eta = if rate > 0.0 {
                format!(
                    " eta {:.0}s",
                    self.total.saturating_sub(self.position) as f64 / rate
                )
            } else {
                String::new()
            };
            format!(
                "{} {}/{} ({pct:.0}%) {rate:.1}/s {secs:.0}s{eta}",
                self.label, self.position, self.total
            )
        } else {
            format!("{} {} {rate:.1}/s {secs:.0}s", self.label, self.position)
        };
        if !self.message.is_empty() {
            line += &format!(" | {}", self.message);
        }
        line
    }
}

/// The options of `progress(total, label, opts)`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ProgressOptions {
    /// Show the position, the rate and the ETA (true); false leaves the bar,
    /// the elapsed time and the message.
    counts: bool,
}

impl Default for ProgressOptions {
    fn default() -> Self {
        ProgressOptions { counts: true }
    }
}

#[export_module]
pub mod progress_module {
    use super::Progress;
    use rhai::INT;

    /// A progress display towards `total` steps (0 if unknown), labelled `label`.
    pub fn progress(total: INT, label: &str) -> Progress {
        Progress::new(total.max(0) as u64, label)
    }
    /// `progress(total, label)` with options: `counts` (true) shows the position, the rate
    /// and the ETA; false leaves only the bar, the elapsed time and the message, for a
    /// caller that writes its own step count and ETA into the message (train.rhai).
    #[rhai_fn(name = "progress", return_raw)]
    pub fn progress_with(
        total: INT,
        label: &str,
        opts: rhai::Map,
    ) -> Result<Progress, Box<rhai::EvalAltResult>> {
        let o: ProgressOptions = crate::script::args::settings_from_map(
            &opts,
            "progress",
            &ProgressOptions::default(),
            &[],
        )?;
        Ok(Progress::with_counts(total.max(0) as u64, label, o.counts))
    }
    /// Advances by `n` steps.
    #[rhai_fn(pure)]
    pub fn inc(p: &mut Progress, n: INT) {
        p.update(|s| s.position = s.position.saturating_add(n.max(0) as u64));
    }
    /// Advances by one step.
    #[rhai_fn(name = "inc", pure)]
    pub fn inc_one(p: &mut Progress) {
        inc(p, 1);
    }
    /// Sets the position to `n` steps.
    #[rhai_fn(name = "set_position", pure)]
    pub fn set_position(p: &mut Progress, n: INT) {
        p.update(|s| s.position = n.max(0) as u64);
    }
    /// Shows `message` beside the counter (e.g. the latest loss).
    #[rhai_fn(pure)]
    pub fn set_message(p: &mut Progress, message: &str) {
        p.update(|s| s.message = message.to_string());
    }
    /// Sets the position to `n` steps and the message at once (one line, not two).
    #[rhai_fn(name = "set", pure)]
    pub fn set(p: &mut Progress, n: INT, message: &str) {
        p.update(|s| {
            s.position = n.max(0) as u64;
            s.message = message.to_string();
        });
    }
    /// The current position.
    #[rhai_fn(get = "position", pure)]
    pub fn position(p: &mut Progress) -> INT {
        p.0.borrow().position as INT
    }
    /// Ends the display (prints the final line when not on a terminal).
    #[rhai_fn(pure)]
    pub fn finish(p: &mut Progress) {
        p.finish();
    }
}

/// Registers `progress(...)` and the `Progress` type.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<Progress>();
    engine.register_global_module(rhai::exported_module!(progress_module).into());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(total: u64, position: u64, counts: bool) -> State {
        State {
            label: "walker-walk".into(),
            total,
            position,
            message: "prefill | 984/1000000 env steps | ETA 3h20m".into(),
            started: Instant::now(),
            finished: false,
            counts,
            display: Display::Lines {
                every: Duration::from_secs(10),
                last: Instant::now(),
            },
        }
    }

    #[test]
    fn a_line_without_counts_has_no_position_rate_or_eta_of_its_own() {
        let line = state(1_000_000, 984, false).line();
        assert_eq!(
            line,
            "walker-walk [0:00:00] 0% | prefill | 984/1000000 env steps | ETA 3h20m"
        );
        assert!(!line.contains("/s") && !line.contains("eta"), "{line}");
    }

    #[test]
    fn a_line_with_counts_keeps_the_counter_rate_and_eta() {
        let line = state(100, 50, true).line();
        assert!(line.starts_with("walker-walk 50/100 (50%) "), "{line}");
        assert!(line.contains("/s"), "{line}");
    }
}
