//! The replay and run-folder script APIs through real scripts
//! (`tests/scripts/train/*.rhai`), and checkpoint corruption.

mod train;

use train::{repo, run_script, scratch};

#[test]
fn replay_never_crosses_episodes_and_converts_pixels_once() {
    let dir = scratch("replay");
    let _ = run_script(
        &repo().join("tests/scripts/train/replay_boundaries.rhai"),
        &[],
        &dir,
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_folder_metrics_checkpoints_and_nan_detection() {
    let dir = scratch("run-folder");
    let _ = run_script(
        &repo().join("tests/scripts/train/run_folder.rhai"),
        &[],
        &dir,
    )
    .unwrap();
    for f in [
        "run/config.json",
        "run/metrics.jsonl",
        "run/plots/curve.png",
        "run/plots/dist.png",
        "run/videos/v.gif",
    ] {
        assert!(dir.join(f).is_file(), "{f} was not written");
    }
    let config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run/config.json")).unwrap()).unwrap();
    assert_eq!(config["settings"]["task"], "walker-walk");
    assert!(
        config["versions"]["libtorch"].is_string() && config["versions"]["drive"].is_string(),
        "{config}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two checkpoints; the newest is corrupted: resuming refuses it with a
/// message naming the part, uses the older, and leaves the corrupted one
/// in place (never overwritten: the next checkpoint gets a new number).
#[test]
fn corrupted_checkpoint_is_refused_and_the_older_survives() {
    let dir = scratch("corrupt");
    let script = dir.join("ckpt.rhai");
    std::fs::write(
        &script,
        r#"
        let run = open_run(run_dir(), #{ task: "t" });
        let n = setting("n", 0);
        let ck = run.resume_point();
        let start = if ck == () { 0 } else { ck.json("state.json").n };
        for i in 0..n {
            let w = run.begin_checkpoint(#{ task: "t" });
            w.put_json("state.json", #{ n: start + i + 1 });
            let rb = replay(#{ capacity: 10, seed: 1 });
            rb.add(#{ obs: full([2], 1.0), reward: 0.0, discount: 1.0, first: true, last: true }, [0.0]);
            w.put_replay(rb);
            w.commit();
        }
        start
        "#,
    )
    .unwrap();
    let run_dir = dir.join("run");
    let _ = run_script(&script, &["n=2"], &run_dir).unwrap();
    let ckpts = run_dir.join("checkpoints");
    let newest = ckpts.join("ckpt-000001");
    let state = newest.join("state.json");
    let mut bytes = std::fs::read(&state).unwrap();
    bytes[3] ^= 0x20; // same length, other content: only the CRC catches it
    std::fs::write(&state, &bytes).unwrap();
    // Resuming reads the older checkpoint (n = 1) and writes ckpt-000002.
    let (value, _) = run_script(&script, &["n=1"], &run_dir).unwrap();
    assert_eq!(
        value.as_int().unwrap(),
        1,
        "resumed from the older checkpoint"
    );
    assert_eq!(
        std::fs::read(&state).unwrap(),
        bytes,
        "the corrupted checkpoint is left as it was"
    );
    assert!(ckpts.join("ckpt-000002").is_dir());
    // Opening the corrupted one directly is a clear error naming the part.
    let (err, _) = match run_script(
        &{
            let s = dir.join("open.rhai");
            std::fs::write(
                &s,
                format!("open_checkpoint({:?});", newest.display().to_string()),
            )
            .unwrap();
            s
        },
        &[],
        &dir.join("other"),
    ) {
        Err(e) => (e, ()),
        Ok(_) => panic!("a corrupted checkpoint opened"),
    };
    assert!(err.contains("state.json is corrupted"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn environment_steps_go_into_the_replay() {
    let dir = scratch("env-replay");
    let _ = run_script(
        &repo().join("tests/scripts/train/env_into_replay.rhai"),
        &[],
        &dir,
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
