//! Resuming: a run interrupted (SIGINT/SIGTERM's flag) and resumed, and a
//! run stopped at a step budget and continued, both give the same metrics
//! as an uninterrupted run, bitwise on the CPU (timing keys aside).
//! One test in its own binary: the interrupt flag is process-wide.

mod train;

use train::{copy_dir, metrics, repo, reproducible, run_with, scratch, tiny_with};

#[test]
fn interrupted_and_continued_runs_match_an_uninterrupted_one() {
    let dir = scratch("resume");
    let quick = repo().join("scripts/quick.rhai");
    let full = tiny_with(&[]);
    let reference = dir.join("reference");
    let _ = run_with(&quick, &full, &reference).unwrap();
    let want = reproducible(&metrics(&reference));
    assert!(want.len() > 8, "{want:?}");

    // Stop at 200 env steps, then continue to 400 (steps may change on resume).
    let split = dir.join("split");
    let _ = run_with(&quick, &tiny_with(&["steps=200"]), &split).unwrap();
    let _ = run_with(&quick, &full, &split).unwrap();
    assert_eq!(
        reproducible(&metrics(&split)),
        want,
        "continued run differs"
    );

    // Interrupt once the second training phase was logged (wherever the loop is then).
    let interrupted = dir.join("interrupted");
    let watch = interrupted.join("metrics.jsonl");
    let waiter = std::thread::spawn(move || {
        for _ in 0..6000 {
            let text = std::fs::read_to_string(&watch).unwrap_or_default();
            if text.matches("\"kind\":\"train\"").count() >= 2 {
                drive::interrupts::request_interrupt();
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        false
    });
    let (value, _) = run_with(&quick, &full, &interrupted).unwrap();
    assert!(
        waiter.join().unwrap(),
        "the run ended before it could be interrupted"
    );
    drive::interrupts::reset_interrupt();
    let first: Vec<_> = metrics(&interrupted);
    assert!(
        first.len() < want.len(),
        "the interrupt did not stop the run early (stopped: {value:?})"
    );
    let _ = run_with(&quick, &full, &interrupted).unwrap();
    assert_eq!(
        reproducible(&metrics(&interrupted)),
        want,
        "resumed run differs"
    );

    // kill -9 after the last checkpoint's predecessor: the newest checkpoint
    // never got published (only an unfinished temporary folder) and
    // metrics.jsonl holds lines past the older one, the last cut mid-line.
    let crashed = dir.join("crashed");
    copy_dir(&reference, &crashed);
    let ckpts = crashed.join("checkpoints");
    let newest = drive::run::Checkpoints::new(&ckpts, 2)
        .unwrap()
        .list()
        .unwrap()
        .pop()
        .unwrap()
        .1;
    std::fs::rename(&newest, ckpts.join(".tmp-ckpt-000009")).unwrap();
    let mut tail = std::fs::OpenOptions::new()
        .append(true)
        .open(crashed.join("metrics.jsonl"))
        .unwrap();
    std::io::Write::write_all(&mut tail, b"{\"kind\":\"train\",\"env_st").unwrap();
    drop(tail);
    let _ = run_with(&quick, &full, &crashed).unwrap();
    assert_eq!(
        reproducible(&metrics(&crashed)),
        want,
        "run resumed after a crash differs"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
