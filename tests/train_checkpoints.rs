//! Resuming from damaged or foreign checkpoints: the newest checkpoint
//! that verifies (size and CRC-32) but does not restore is refused like a
//! corrupted one, and the run falls back to the previous good checkpoint;
//! a checkpoint of other settings with the same shapes is refused too.
//! Each fallback must still give the metrics of an uninterrupted run.

mod train;

use std::path::{Path, PathBuf};

use serde_json::Value;
use train::{copy_dir, metrics, reproducible, run_with, scratch, tiny_with};

/// The published checkpoints of a run folder, oldest first.
fn checkpoints(run: &Path) -> Vec<PathBuf> {
    drive::run::Checkpoints::new(run.join("checkpoints"), 2)
        .unwrap()
        .list()
        .unwrap()
        .into_iter()
        .map(|(_, p)| p)
        .collect()
}

/// Replaces part `name` of checkpoint `ck` by `bytes` and rewrites its
/// manifest entry to match: the checkpoint still verifies.
fn replace_part(ck: &Path, name: &str, bytes: &[u8]) {
    std::fs::write(ck.join(name), bytes).unwrap();
    let manifest_path = ck.join("MANIFEST.json");
    let mut manifest: Value =
        serde_json::from_slice(&std::fs::read(&manifest_path).unwrap()).unwrap();
    let entry = manifest["files"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|f| f["path"] == name)
        .unwrap();
    entry["bytes"] = bytes.len().into();
    entry["crc32"] = crc32fast::hash(bytes).into();
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&manifest).unwrap(),
    )
    .unwrap();
    drive::run::Checkpoint::open(ck).expect("the doctored checkpoint still verifies");
}

/// A script that runs the loop and returns its counters (`resumed_from` among them).
fn loop_script(dir: &Path) -> PathBuf {
    let path = dir.join("loop.rhai");
    std::fs::write(
        &path,
        "import \"train\" as train;\ntrain::run(train::config(#{}))\n",
    )
    .unwrap();
    path
}

/// The checkpoint a run resumed from (what `train::run` returns).
fn resumed_from(value: &rhai::Dynamic) -> String {
    let map = value.clone().cast::<rhai::Map>();
    map["resumed_from"].to_string()
}

#[test]
fn checkpoints_that_verify_but_do_not_restore_fall_back_to_the_previous() {
    let dir = scratch("fallback");
    let quick = loop_script(&dir);
    let settings = tiny_with(&[]);
    let reference = dir.join("reference");
    let _ = run_with(&quick, &settings, &reference).unwrap();
    let want = reproducible(&metrics(&reference));
    let cks = checkpoints(&reference);
    assert_eq!(cks.len(), 2, "{cks:?}");
    let older = cks[0].file_name().unwrap().to_string_lossy().into_owned();

    // An agent checkpoint of other shapes (agent.units 8), from a short run.
    let other = dir.join("other-shapes");
    let _ = run_with(&quick, &tiny_with(&["agent.units=8", "steps=100"]), &other).unwrap();
    let other_agent = std::fs::read(checkpoints(&other).pop().unwrap().join("agent.ckpt")).unwrap();

    let cases: [(&str, &str, Vec<u8>); 4] = [
        ("state-not-json", "state.json", b"{ not json".to_vec()),
        ("state-not-counters", "state.json", b"[1, 2, 3]".to_vec()),
        ("garbage-model", "world_model.ckpt", vec![0x5a; 4096]),
        ("other-shapes", "agent.ckpt", other_agent),
    ];
    for (tag, part, bytes) in cases {
        let run = dir.join(tag);
        copy_dir(&reference, &run);
        replace_part(checkpoints(&run).last().unwrap(), part, &bytes);
        let (value, _) = run_with(&quick, &settings, &run).unwrap_or_else(|e| panic!("{tag}: {e}"));
        assert!(
            resumed_from(&value).ends_with(&older),
            "{tag}: resumed from {}",
            resumed_from(&value)
        );
        assert_eq!(
            reproducible(&metrics(&run)),
            want,
            "{tag}: the run resumed from the older checkpoint differs"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_of_other_settings_with_the_same_shapes_is_refused() {
    let dir = scratch("foreign");
    let quick = loop_script(&dir);
    let settings = tiny_with(&["steps=200"]);
    let run = dir.join("run");
    let _ = run_with(&quick, &settings, &run).unwrap();
    let own = checkpoints(&run).pop().unwrap();
    // Another horizon: every tensor has the same shape.
    let foreign_run = dir.join("foreign");
    let _ = run_with(
        &quick,
        &tiny_with(&["steps=200", "agent.horizon=5"]),
        &foreign_run,
    )
    .unwrap();
    let foreign = checkpoints(&foreign_run).pop().unwrap();
    copy_dir(&foreign, &run.join("checkpoints/ckpt-000099"));

    let (value, _) = run_with(&quick, &settings, &run).unwrap();
    let used = resumed_from(&value);
    assert!(
        used.ends_with(&own.file_name().unwrap().to_string_lossy().into_owned()),
        "resumed from {used}, not the run's own checkpoint"
    );
    // Only the foreign one: an error naming the setting that differs.
    for ck in checkpoints(&run) {
        if !ck.ends_with("ckpt-000099") {
            std::fs::remove_dir_all(ck).unwrap();
        }
    }
    let err = run_with(&quick, &settings, &run).unwrap_err();
    assert!(
        err.contains("has checkpoints but none restores") && err.contains("agent.horizon: 5 -> 3"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rewrites the tensor file `from` into `to` without the entry `drop`
/// (a file whose parameters load but whose optimiser state does not).
fn without_entry(from: &Path, to: &Path, what: &str, drop: &str) {
    let tensors = drive::nn::checkpoint::load_tensors(from, what, tch::Device::Cpu).unwrap();
    assert!(
        tensors.contains_key(drop),
        "{drop} not in {}",
        from.display()
    );
    let mut kept: Vec<(String, tch::Tensor)> =
        tensors.into_iter().filter(|(k, _)| k != drop).collect();
    kept.sort_by(|a, b| a.0.cmp(&b.0));
    drive::nn::checkpoint::save_tensors(to, what, &kept).unwrap();
}

fn snapshot(params: Vec<(String, tch::Tensor)>) -> Vec<(String, tch::Tensor)> {
    params
        .into_iter()
        .map(|(k, t)| (k, t.detach().copy()))
        .collect()
}

fn same(a: &[(String, tch::Tensor)], b: &[(String, tch::Tensor)]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.0 == y.0 && x.1.equal(&y.1))
}

/// `wm.load` and `ag.load` validate every part before they write any: a file
/// whose parameters fit but whose optimiser state is missing leaves the model
/// exactly as it was.
#[test]
fn failed_loads_leave_the_models_untouched() {
    use drive::agent::{ActorCriticConfig, Agent, AgentConfig};
    use drive::nn::MlpConfig;
    use drive::world_model::{ObservationConfig, WorldModel, WorldModelConfig};
    let dir = scratch("transactional");
    let mlp = MlpConfig {
        layers: 1,
        units: 8,
        ..MlpConfig::default()
    };
    let cfg = WorldModelConfig {
        observation: ObservationConfig::Proprio {
            dim: 3,
            embed: 8,
            mlp,
        },
        action_dim: 2,
        stoch: 4,
        belief: 8,
        hidden: 8,
        reward_mlp: mlp,
        ..WorldModelConfig::default()
    };
    let saved = WorldModel::new_seeded(cfg.clone(), tch::Device::Cpu, 1).unwrap();
    saved.save(&dir.join("wm.ckpt")).unwrap();
    let first = saved.var_store().variables().into_keys().min().unwrap();
    without_entry(
        &dir.join("wm.ckpt"),
        &dir.join("wm-bad.ckpt"),
        "world_model",
        &format!("opt.exp_avg_sq.{first}"),
    );
    let mut wm = WorldModel::new_seeded(cfg, tch::Device::Cpu, 2).unwrap();
    let before = snapshot(wm.var_store().variables().into_iter().collect());
    let err = format!("{:#}", wm.load(&dir.join("wm-bad.ckpt")).unwrap_err());
    assert!(err.contains("is missing"), "{err}");
    let mut after: Vec<_> = wm.var_store().variables().into_iter().collect();
    let mut before = before;
    before.sort_by(|a, b| a.0.cmp(&b.0));
    after.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(same(&before, &after), "a failed wm.load changed parameters");
    wm.load(&dir.join("wm.ckpt")).unwrap();

    let agent_cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: 12,
            action_size: 2,
            units: 8,
            layers: 1,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    };
    let saved = Agent::new_seeded(agent_cfg.clone(), 1).unwrap();
    saved.save(&dir.join("ag.ckpt")).unwrap();
    let (name, _) = saved
        .named_parameters()
        .into_iter()
        .find(|(k, _)| k.starts_with("value."))
        .unwrap();
    without_entry(
        &dir.join("ag.ckpt"),
        &dir.join("ag-bad.ckpt"),
        "drive_agent",
        &format!("value_opt.exp_avg.{name}"),
    );
    let mut ag = Agent::new_seeded(agent_cfg, 2).unwrap();
    let before = snapshot(ag.named_parameters());
    let err = format!("{:#}", ag.load(&dir.join("ag-bad.ckpt")).unwrap_err());
    assert!(err.contains("is missing"), "{err}");
    assert!(
        same(&before, &ag.named_parameters()),
        "a failed ag.load changed parameters"
    );
    ag.load(&dir.join("ag.ckpt")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run killed (kill -9) before its first checkpoint leaves records, the
/// last one perhaps half written. Run again, it starts over: its records
/// are those of an uninterrupted run, once, with no partial line.
#[test]
fn a_run_killed_before_its_first_checkpoint_starts_over_with_clean_records() {
    let dir = scratch("killed-early");
    let quick = loop_script(&dir);
    let settings = tiny_with(&[]);
    let reference = dir.join("reference");
    let _ = run_with(&quick, &settings, &reference).unwrap();
    let want = reproducible(&metrics(&reference));

    // What a kill before the first checkpoint leaves: the folder, some
    // records, a cut-off line, no checkpoint.
    let run = dir.join("killed");
    copy_dir(&reference, &run);
    for ck in checkpoints(&run) {
        std::fs::remove_dir_all(ck).unwrap();
    }
    let lines = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let mut kept: String = lines.lines().take(3).map(|l| format!("{l}\n")).collect();
    kept.push_str("{\"kind\":\"train\",\"env_st");
    std::fs::write(run.join("metrics.jsonl"), kept).unwrap();

    let (value, _) = run_with(&quick, &settings, &run).unwrap();
    assert_eq!(resumed_from(&value), "");
    assert_eq!(reproducible(&metrics(&run)), want);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The env steps each published checkpoint holds, oldest first.
fn checkpoint_steps(run: &Path) -> Vec<(PathBuf, i64)> {
    checkpoints(run)
        .into_iter()
        .map(|ck| {
            let steps = drive::run::Checkpoint::open(&ck).unwrap().meta()["env_steps"]
                .as_i64()
                .unwrap();
            (ck, steps)
        })
        .collect()
}

/// Resuming writes no checkpoint of the step it resumed from: that would
/// only prune an older, distinct one. Neither a run resumed to go on
/// (steps 200 -> 400) nor a finished one run again loses a checkpoint.
#[test]
fn resuming_writes_no_second_checkpoint_of_the_same_step() {
    let dir = scratch("no-redundant");
    let quick = loop_script(&dir);
    let run = dir.join("run");
    let _ = run_with(&quick, &tiny_with(&["steps=200"]), &run).unwrap();
    let first = checkpoint_steps(&run);
    assert_eq!(first.iter().map(|c| c.1).collect::<Vec<_>>(), vec![200]);

    let _ = run_with(&quick, &tiny_with(&["steps=400"]), &run).unwrap();
    let longer = checkpoint_steps(&run);
    assert_eq!(
        longer.iter().map(|c| c.1).collect::<Vec<_>>(),
        vec![200, 400],
        "{longer:?}"
    );
    assert_eq!(
        longer[0].0, first[0].0,
        "the checkpoint resumed from was pruned"
    );

    // A finished run, run again: nothing to add, nothing lost.
    let _ = run_with(&quick, &tiny_with(&["steps=400"]), &run).unwrap();
    assert_eq!(checkpoint_steps(&run), longer);
    let _ = std::fs::remove_dir_all(&dir);
}
