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
    display: Display,
}

enum Display {
    Bar(indicatif::ProgressBar),
    Lines { every: Duration, last: Instant },
}

impl Progress {
    /// A progress counter towards `total` (0 means unknown).
    pub fn new(total: u64, label: &str) -> Self {
        let display = if std::io::stderr().is_terminal()
            && std::env::var_os("DRIVE_PROGRESS_PLAIN").is_none()
        {
            let bar = if total > 0 {
                indicatif::ProgressBar::new(total)
            } else {
                indicatif::ProgressBar::new_spinner()
            };
            let template = if total > 0 {
                "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}, eta {eta}) {msg}"
            } else {
                "{prefix} [{elapsed_precise}] {spinner} {pos} ({per_sec}) {msg}"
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
    /// `train 500/1000 (50%) 120.5/s 4s eta 4s | loss 0.3`
    fn line(&self) -> String {
        let secs = self.started.elapsed().as_secs_f64();
        let rate = if secs > 0.0 {
            self.position as f64 / secs
        } else {
            0.0
        };
        let mut line = if self.total > 0 {
            let pct = 100.0 * self.position as f64 / self.total as f64;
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

#[export_module]
pub mod progress_module {
    use super::Progress;
    use rhai::INT;

    /// A progress display towards `total` steps (0 if unknown), labelled `label`.
    pub fn progress(total: INT, label: &str) -> Progress {
        Progress::new(total.max(0) as u64, label)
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
