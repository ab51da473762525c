//! Wall-clock phases of an update, for `drive bench learner --profile`.
//!
//! The models mark their phases with [`time`] (`"wm/decode"`,
//! `"actor/backward"`, ...). Outside [`collect`] that is one thread-local
//! read; inside, each phase's seconds add up by name. On the CPU libtorch
//! runs every kernel before returning, so a phase's wall time is its
//! kernels' time; on CUDA the caller synchronises around the whole update
//! only, so phases there measure launch time and are not reported.

use std::cell::RefCell;
use std::time::Instant;

thread_local! {
    static PHASES: RefCell<Option<Vec<(&'static str, f64)>>> = const { RefCell::new(None) };
}

/// Runs `f` as the phase `name` (seconds added to its total when collecting).
pub fn time<T>(name: &'static str, f: impl FnOnce() -> T) -> T {
    if PHASES.with(|p| p.borrow().is_none()) {
        return f();
    }
    let t0 = Instant::now();
    let out = f();
    let secs = t0.elapsed().as_secs_f64();
    PHASES.with(|p| {
        if let Some(phases) = p.borrow_mut().as_mut() {
            match phases.iter_mut().find(|(n, _)| *n == name) {
                Some((_, total)) => *total += secs,
                None => phases.push((name, secs)),
            }
        }
    });
    out
}

/// Runs `f` collecting its phases: their names in first-seen order with
/// their total seconds. Phases nested in another are counted in both.
pub fn collect<T>(f: impl FnOnce() -> T) -> (T, Vec<(&'static str, f64)>) {
    let before = PHASES.with(|p| p.borrow_mut().replace(Vec::new()));
    let out = f();
    let phases = PHASES.with(|p| std::mem::replace(&mut *p.borrow_mut(), before));
    (out, phases.unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_add_up_by_name_only_while_collecting() {
        assert_eq!(time("outside", || 3), 3);
        let ((), phases) = collect(|| {
            for _ in 0..2 {
                time("a", || {
                    std::thread::sleep(std::time::Duration::from_millis(2))
                });
            }
            time("b", || ());
        });
        let names: Vec<_> = phases.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["a", "b"]);
        assert!(phases[0].1 >= 0.004, "{phases:?}");
        let ((), again) = collect(|| ());
        assert!(
            again.is_empty(),
            "nothing from the earlier collection or from outside"
        );
    }
}
