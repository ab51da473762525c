use super::*;
use crate::replay::{Pixels, ReplayBuffer, Step};

fn tempdir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-run-{tag}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn small_replay() -> ReplayBuffer {
    let mut rb = ReplayBuffer::new(100, 2).unwrap();
    for t in 0..12 {
        let frame = [t as u8; 12];
        rb.add(Step {
            pixels: Some(Pixels {
                data: &frame,
                shape: [3, 2, 2],
            }),
            proprio: None,
            action: &[t as f32],
            reward: 1.0,
            discount: 1.0,
            first: t == 0,
            last: t == 11,
        })
        .unwrap();
    }
    rb
}

/// Writes a checkpoint holding a blob, a JSON part, a file written by a
/// "learner" and the replay buffer.
fn write_checkpoint(ck: &Checkpoints, step: u64) -> Checkpoint {
    let mut w = ck
        .begin(json!({ "env_steps": step, "task": "walker-walk" }))
        .unwrap();
    w.put_bytes("model.pt", &[step as u8; 100]).unwrap();
    w.put_json("state.json", &json!({ "env_steps": step }))
        .unwrap();
    fs::write(w.path("agent/optim.pt").unwrap(), [7u8; 33]).unwrap();
    w.put_replay(&small_replay()).unwrap();
    w.commit().unwrap()
}

#[test]
fn checkpoint_round_trip() {
    let dir = tempdir("round-trip");
    let ck = Checkpoints::new(dir.join("checkpoints"), 2).unwrap();
    let written = write_checkpoint(&ck, 5000);
    let back = Checkpoint::open(written.path()).unwrap();
    assert_eq!(back.bytes("model.pt").unwrap(), vec![136u8; 100]);
    assert_eq!(back.json("state.json").unwrap()["env_steps"], 5000);
    assert_eq!(
        fs::read(back.file("agent/optim.pt").unwrap()).unwrap(),
        vec![7u8; 33]
    );
    let mut rb = back.replay(None).unwrap();
    let mut orig = small_replay();
    assert_eq!(rb.episode_lengths(), vec![12]);
    let (a, b) = (rb.sample(4, 3).unwrap(), orig.sample(4, 3).unwrap());
    assert!(a.obs.equal(&b.obs));
    let err = back.file("missing.pt").unwrap_err().to_string();
    assert!(err.contains("no part \"missing.pt\""), "{err}");
    back.check_meta(&json!({ "task": "walker-walk" })).unwrap();
    let err = back
        .check_meta(&json!({ "task": "cheetah-run" }))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("task: checkpoint has \"walker-walk\", this run has \"cheetah-run\""),
        "{err}"
    );
    assert!(ck.begin(json!({})).unwrap().path("../escape").is_err());
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn checkpoint_write_is_atomic_and_keeps_the_previous() {
    let dir = tempdir("atomic");
    let ck = Checkpoints::new(dir.join("checkpoints"), 2).unwrap();
    write_checkpoint(&ck, 1000);
    // A write that dies before commit: nothing published, the old one intact.
    {
        let mut w = ck.begin(json!({ "env_steps": 2000 })).unwrap();
        w.put_bytes("model.pt", &[1u8; 10]).unwrap();
        // dropped without commit, as a crash would leave it
    }
    let (latest, refused) = ck.latest().unwrap();
    assert!(refused.is_empty());
    assert_eq!(latest.unwrap().meta()["env_steps"], 1000);
    assert_eq!(ck.list().unwrap().len(), 1);
    // The next write clears the leftover, numbers past it, keeps 2.
    write_checkpoint(&ck, 2000);
    write_checkpoint(&ck, 3000);
    let names: Vec<u64> = ck.list().unwrap().iter().map(|(s, _)| *s).collect();
    assert_eq!(names, vec![2, 3]);
    let leftovers = fs::read_dir(ck.dir()).unwrap().filter(|e| {
        e.as_ref()
            .unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with(".tmp")
    });
    assert_eq!(leftovers.count(), 0);
    assert_eq!(ck.latest().unwrap().0.unwrap().meta()["env_steps"], 3000);
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn corrupted_checkpoint_is_refused_and_the_older_survives() {
    let dir = tempdir("corrupt");
    let ck = Checkpoints::new(dir.join("checkpoints"), 2).unwrap();
    write_checkpoint(&ck, 1000);
    let newest = write_checkpoint(&ck, 2000);
    // Flip one byte of the newest checkpoint's replay pixels.
    let victim = newest.path().join("replay/replay-pixels/ep-0000000000.u8");
    let mut bytes = fs::read(&victim).unwrap();
    bytes[5] ^= 0x40;
    fs::write(&victim, &bytes).unwrap();
    let err = Checkpoint::open(newest.path()).unwrap_err().to_string();
    assert!(
        err.contains("replay/replay-pixels/ep-0000000000.u8 is corrupted"),
        "{err}"
    );
    let (latest, refused) = ck.latest().unwrap();
    assert_eq!(latest.unwrap().meta()["env_steps"], 1000);
    assert_eq!(refused.len(), 1);
    assert!(refused[0].reason.contains("corrupted"));
    // A truncated manifest is refused too, naming the manifest.
    let third = write_checkpoint(&ck, 3000);
    fs::write(third.path().join("MANIFEST.json"), b"{ \"format\": 1,").unwrap();
    let err = Checkpoint::open(third.path()).unwrap_err().to_string();
    assert!(err.contains("MANIFEST.json does not parse"), "{err}");
    // Neither damaged checkpoint was overwritten or removed.
    assert_eq!(fs::read(&victim).unwrap(), bytes);
    assert!(third.path().exists());
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn run_dir_writes_config_and_refuses_other_settings() {
    let dir = tempdir("config").join("run");
    let settings = json!({ "task": "walker-walk", "seed": 0, "steps": 1000 });
    let run = RunDir::open(&dir, &settings, &json!({ "mujoco": "3.17.0" })).unwrap();
    assert!(!run.resumed());
    for sub in ["checkpoints", "plots", "videos"] {
        assert!(dir.join(sub).is_dir());
    }
    let config: Value =
        serde_json::from_slice(&fs::read(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["settings"]["task"], "walker-walk");
    assert_eq!(config["versions"]["mujoco"], "3.17.0");
    assert_eq!(config["versions"]["drive"], env!("CARGO_PKG_VERSION"));
    drop(run);
    // A longer run may resume; another task may not.
    let longer = json!({ "task": "walker-walk", "seed": 0, "steps": 5000 });
    assert!(RunDir::open(&dir, &longer, &json!({})).unwrap().resumed());
    let other = json!({ "task": "cheetah-run", "seed": 0, "steps": 1000 });
    let err = RunDir::open(&dir, &other, &json!({}))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("task: \"walker-walk\" -> \"cheetah-run\""),
        "{err}"
    );
    let _ = fs::remove_dir_all(dir.parent().unwrap());
}

/// A folder made under an older default (the state vector's Normal before
/// symlog_mse) is refused with the flags that give its values back.
#[test]
fn a_refused_resume_names_the_set_flags_of_the_folders_values() {
    let dir = tempdir("hint").join("run");
    let made = json!({ "wm": { "reconstruction": "normal_log_lik", "obs_std": 0.1, "units": 64 } });
    drop(RunDir::open(&dir, &made, &json!({})).unwrap());
    let now = json!({ "wm": { "reconstruction": "symlog_mse", "obs_std": 0.3, "units": 64 } });
    let err = RunDir::open(&dir, &now, &json!({}))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--set wm.obs_std=0.1 --set wm.reconstruction=normal_log_lik"),
        "{err}"
    );
    let resumed = RunDir::open(&dir, &made, &json!({})).unwrap();
    assert!(resumed.resumed());
    drop(resumed);
    // A value no flag spells (a map, a key the folder lacks) gets no flag.
    let change = SettingChange {
        key: "grid".into(),
        old: None,
        new: Some(json!(1)),
    };
    assert_eq!(change.set_flag(), None);
    let _ = fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn resume_cuts_metrics_back_to_the_checkpoint() {
    let dir = tempdir("resume").join("run");
    let settings = json!({ "task": "cartpole-swingup" });
    let mut run = RunDir::open(&dir, &settings, &json!({})).unwrap();
    run.metrics()
        .write(&json!({ "env_steps": 1, "loss": 0.5 }))
        .unwrap();
    let w = run.begin_checkpoint(json!({ "env_steps": 1 })).unwrap();
    w.commit().unwrap();
    // Lines after the checkpoint, then a kill.
    run.metrics()
        .write(&json!({ "env_steps": 2, "loss": 0.4 }))
        .unwrap();
    assert!(run.metrics().write(&json!([1, 2])).is_err());
    drop(run);
    let mut run = RunDir::open(&dir, &settings, &json!({})).unwrap();
    let ckpt = run.resume_point().unwrap().unwrap();
    assert_eq!(ckpt.meta()["env_steps"], 1);
    let records = read_metrics(&dir.join("metrics.jsonl")).unwrap();
    assert_eq!(records.len(), 1);
    assert_eq!(records[0]["env_steps"], 1);
    // Appending continues after the cut.
    run.metrics()
        .write(&json!({ "env_steps": 2, "loss": 0.4 }))
        .unwrap();
    assert_eq!(read_metrics(&dir.join("metrics.jsonl")).unwrap().len(), 2);
    let _ = fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn a_partial_last_metrics_line_is_ignored() {
    let dir = tempdir("partial");
    let path = dir.join("metrics.jsonl");
    fs::write(&path, "{\"a\": 1}\n{\"a\": 2}\n{\"a\": 3").unwrap();
    assert_eq!(read_metrics(&path).unwrap().len(), 2);
    fs::write(&path, "{\"a\": 1}\nnot json\n").unwrap();
    let err = read_metrics(&path).unwrap_err().to_string();
    assert!(err.contains("metrics.jsonl:2"), "{err}");
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn plots_are_written_as_png() {
    let dir = tempdir("plots");
    let metrics = dir.join("metrics.jsonl");
    let mut w = MetricsWriter::open(&metrics).unwrap();
    for i in 0..20 {
        let step = i as f64 * 1000.0;
        w.write(&json!({ "env_steps": step, "model_loss": 50.0 / (1.0 + i as f64), "kl1": 0.1 * i as f64 }))
            .unwrap();
        if i % 5 == 4 {
            w.write(&json!({ "env_steps": step, "eval_return": 10.0 * i as f64 }))
                .unwrap();
        }
    }
    let png_header = |p: &Path| fs::read(p).unwrap()[..8].to_vec();
    let magic = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    let curve = dir.join("curve.png");
    curves::plot_learning_curve(&metrics, &curve, "env_steps", "eval_return", "walker-walk")
        .unwrap();
    assert_eq!(png_header(&curve), magic);
    let terms = dir.join("terms.png");
    curves::plot_terms(&metrics, &terms, "env_steps", &[]).unwrap();
    assert_eq!(png_header(&terms), magic);
    let err = curves::plot_learning_curve(&metrics, &curve, "env_steps", "nope", "t")
        .unwrap_err()
        .to_string();
    assert!(err.contains("\"nope\""), "{err}");
    let _ = fs::remove_dir_all(&dir);
}

/// A disk replay with closed episodes (pixels of episode `e` all `e + 1`)
/// and an open one, its store at the run's `<run>/replay`.
fn disk_replay(run: &Path) -> ReplayBuffer {
    let mut rb = ReplayBuffer::with_disk(100, 2, crate::replay::default_disk_dir(run)).unwrap();
    for (e, len) in [6usize, 5, 3].into_iter().enumerate() {
        for t in 0..len {
            let frame = [e as u8 + 1; 12];
            rb.add(Step {
                pixels: Some(Pixels {
                    data: &frame,
                    shape: [3, 2, 2],
                }),
                proprio: None,
                action: &[t as f32],
                reward: 1.0,
                discount: 1.0,
                first: t == 0,
                last: e < 2 && t + 1 == len,
            })
            .unwrap();
        }
    }
    rb
}

fn flip_a_byte(path: &Path) {
    let mut bytes = fs::read(path).unwrap();
    bytes[5] ^= 0x40;
    fs::write(path, bytes).unwrap();
}

/// A checkpoint's pixel files never share storage with the live store (one
/// flipped byte there used to damage the store and every checkpoint, all
/// hard links of one file), and a damaged one is repaired from the store's
/// intact copy when the run resumes.
#[test]
fn disk_replay_checkpoints_are_independent_of_the_store_and_repaired_from_it() {
    let root = tempdir("disk-replay").join("run");
    let settings = json!({ "task": "cartpole-swingup" });
    let mut run = RunDir::open(&root, &settings, &json!({})).unwrap();
    let rb = disk_replay(&root);
    for step in [1, 2] {
        let mut w = run.begin_checkpoint(json!({ "env_steps": step })).unwrap();
        w.put_replay(&rb).unwrap();
        w.commit().unwrap();
    }
    let store_file = crate::replay::default_disk_dir(&root).join("ep-0000000000.u8");
    let live = fs::read(&store_file).unwrap();
    let newest = run.checkpoints().list().unwrap().pop().unwrap().1;
    let part = "replay/replay-pixels/ep-0000000000.u8";
    flip_a_byte(&newest.join(part));
    assert_eq!(
        fs::read(&store_file).unwrap(),
        live,
        "the store shares the checkpoint's file"
    );
    // Without the store the damage is found, naming the part.
    let err = format!("{:#}", Checkpoint::open(&newest).unwrap_err());
    assert!(err.contains(part) && err.contains("corrupted"), "{err}");
    drop(run);
    drop(rb);
    // Resuming repairs it from the store and loads the buffer.
    let mut run = RunDir::open(&root, &settings, &json!({})).unwrap();
    let ck = run.resume_point().unwrap().unwrap();
    assert_eq!(ck.path(), newest.as_path());
    assert_eq!(fs::read(newest.join(part)).unwrap(), live);
    let back = ck
        .replay(Some(&crate::replay::default_disk_dir(&root)))
        .unwrap();
    assert_eq!(back.episode_lengths(), vec![6, 5, 3]);
    // A damaged part with no intact copy anywhere stays refused.
    let older = run.checkpoints().list().unwrap()[0].1.clone();
    flip_a_byte(&older.join("replay/replay-pixels/ep-0000000001.u8"));
    flip_a_byte(&crate::replay::default_disk_dir(&root).join("ep-0000000001.u8"));
    let err = format!("{:#}", run.open_candidate(&older).unwrap_err());
    assert!(
        err.contains("ep-0000000001.u8") && err.contains("corrupted"),
        "{err}"
    );
    let _ = fs::remove_dir_all(root.parent().unwrap());
}

#[test]
fn done_marks_a_finished_run_until_it_is_reopened() {
    let dir = tempdir("done").join("run");
    let settings = json!({ "task": "walker-walk", "steps": 1000 });
    let mut run = RunDir::open(&dir, &settings, &json!({})).unwrap();
    assert_eq!(read_done(&dir).unwrap(), None);
    let path = run
        .mark_done(&json!({ "env_steps": 1000, "steps": 1000 }))
        .unwrap();
    assert_eq!(path, dir.join(DONE_FILE));
    assert_eq!(read_done(&dir).unwrap().unwrap()["env_steps"], 1000);
    assert!(run.mark_done(&json!(3)).is_err());
    // No temporary file is left beside it.
    let names: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    drop(run);
    // Reopened (to train on), the folder is unfinished again.
    let longer = json!({ "task": "walker-walk", "steps": 2000 });
    let _run = RunDir::open(&dir, &longer, &json!({})).unwrap();
    assert_eq!(read_done(&dir).unwrap(), None);
    fs::write(dir.join(DONE_FILE), b"{not json").unwrap();
    let err = read_done(&dir).unwrap_err().to_string();
    assert!(err.contains("done.json"), "{err}");
    let _ = fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn a_second_writer_of_one_run_folder_is_refused_naming_the_holder() {
    let dir = tempdir("locked").join("run");
    let settings = json!({ "task": "walker-walk" });
    let first = RunDir::open(&dir, &settings, &json!({})).unwrap();
    let err = format!(
        "{:#}",
        RunDir::open(&dir, &settings, &json!({})).err().unwrap()
    );
    assert!(
        err.contains("in use by another drive process")
            && err.contains(&format!("pid {}", std::process::id())),
        "{err}"
    );
    drop(first);
    let _again = RunDir::open(&dir, &settings, &json!({})).unwrap();
    let _ = fs::remove_dir_all(dir.parent().unwrap());
}

/// A run made before a setting existed resumes when the new run gives it
/// the value that keeps the old computation (`ADDED_SETTINGS`), and is
/// refused at any other value, or when the old run had another.
#[test]
fn settings_added_later_resume_at_their_old_behaviour() {
    let old = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "init_std": 5.0 } });
    let same = json!({ "task": "walker-walk",
        "agent": { "lambda": 0.95, "init_std": 5.0, "actor_dist": "tanh_normal", "actor_entropy": 0.0 } });
    assert!(
        differing_settings(&old, &same).is_empty(),
        "{:?}",
        differing_settings(&old, &same)
    );
    let bonus = json!({ "task": "walker-walk",
        "agent": { "lambda": 0.95, "init_std": 5.0, "actor_dist": "tanh_normal", "actor_entropy": 1e-4 } });
    assert_eq!(
        differing_settings(&old, &bonus),
        vec!["agent.actor_entropy: unset -> 0.0001"]
    );
    let trunc = json!({ "task": "walker-walk",
        "agent": { "lambda": 0.95, "init_std": 5.0, "actor_dist": "trunc_normal", "actor_entropy": 0.0 } });
    assert_eq!(
        differing_settings(&old, &trunc),
        vec![r#"agent.actor_dist: unset -> "trunc_normal""#]
    );
    // Only a key the old run lacks: one it had at another value still differs.
    let had = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "init_std": 5.0, "actor_entropy": 1e-4 } });
    assert_eq!(differing_settings(&had, &same).len(), 1);
}

/// A Dreamer control run made when its `agent` also carried DRIVE's keys at
/// their defaults resumes under the typed config, which no longer writes
/// them (`DROPPED_SETTINGS`); one that had another value is refused. A
/// number written as an int matches the same number as a float.
#[test]
fn settings_dropped_later_resume_at_the_value_they_had() {
    let new = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "gamma": 1.0 } });
    let old = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "gamma": 1,
        "n": 1, "value_min_std": 0.001, "branching": true, "regularizer": true,
        "sample_rewards": true, "value_loss": "closed_form" } });
    assert!(
        differing_settings(&old, &new).is_empty(),
        "{:?}",
        differing_settings(&old, &new)
    );
    let other = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "gamma": 1, "n": 4 } });
    assert_eq!(
        differing_settings(&other, &new),
        vec!["agent.n: 4 -> unset"]
    );
    let gamma = json!({ "task": "walker-walk", "agent": { "lambda": 0.95, "gamma": 0.9 } });
    assert_eq!(
        differing_settings(&gamma, &new),
        vec!["agent.gamma: 0.9 -> 1.0"]
    );
}
