//! Bounded-time fuzzing of what drive reads from files and from the command
//! line: no file content and no `--set` text may make it panic (exit 101)
//! or abort (134); every bad input must be an error.
//!
//! Targets, each for `DRIVE_FUZZ_SECS` seconds (default 2) of seeded cases:
//! - tensor files (`nn::checkpoint`) behind a world model's and an agent's
//!   `load`: random bytes, flipped bytes, truncations, and headers whose
//!   shapes, kinds, offsets and lengths are replaced by hostile values with
//!   the checksum recomputed, so every later check is reached;
//! - checkpoint folders: manifests and replay saves (`replay.json`) with
//!   hostile values, their CRCs fixed up, opened and loaded;
//! - the `--set` parser, on random text;
//! - the permission check: random paths of `..`, links made inside the run
//!   folder, absolute paths and long names, read and written: no file
//!   outside the run folder may be read or touched;
//! - the sweep's inputs: grid values and sbatch options of hostile text
//!   (no line of the sbatch script may run a command), and forged
//!   `sweep.json` files (no run folder may leave the sweep).
//!
//! A failure prints the case's seed; `DRIVE_FUZZ_SEED=N` replays it.

mod train;

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::Value;
use train::copy_dir;

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-fuzz-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `case(rng)` on seeded generators until the time budget is spent
/// (or once, on `DRIVE_FUZZ_SEED`), failing with the seed on a panic.
fn fuzz(target: &str, mut case: impl FnMut(&mut StdRng)) -> usize {
    let budget = std::env::var("DRIVE_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(2.0);
    let seeds: Box<dyn Iterator<Item = u64>> = match std::env::var("DRIVE_FUZZ_SEED") {
        Ok(s) => Box::new(std::iter::once(s.parse().unwrap())),
        Err(_) => Box::new(0..),
    };
    let start = Instant::now();
    let mut cases = 0;
    for seed in seeds {
        if cases > 0 && start.elapsed() > Duration::from_secs_f64(budget) {
            break;
        }
        let mut rng = StdRng::seed_from_u64(seed);
        if std::panic::catch_unwind(AssertUnwindSafe(|| case(&mut rng))).is_err() {
            panic!("{target}: case {seed} panicked (replay it with DRIVE_FUZZ_SEED={seed})");
        }
        cases += 1;
    }
    println!("{target}: {cases} cases in {:.1?}", start.elapsed());
    cases
}

/// A hostile integer: edges of every width, signs, and small values.
fn hostile_int(rng: &mut StdRng) -> Value {
    let pool: [Value; 14] = [
        0.into(),
        1.into(),
        2.into(),
        3.into(),
        (-1).into(),
        (-4).into(),
        (1i64 << 31).into(),
        (1i64 << 40).into(),
        (i64::MAX).into(),
        (i64::MIN).into(),
        (u64::MAX).into(),
        (u64::MAX - 3).into(),
        1e300.into(),
        Value::from(0.5),
    ];
    if rng.random_bool(0.3) {
        Value::from(rng.random_range(-5i64..100))
    } else {
        pool[rng.random_range(0..pool.len())].clone()
    }
}

/// Replaces some of the values in `v` by hostile ones (numbers, strings,
/// nulls, wrong types), drops or duplicates array items and map keys.
fn mutate(v: &mut Value, rng: &mut StdRng, rate: f64) {
    if rng.random_bool(rate * 0.2) {
        *v = match rng.random_range(0..5) {
            0 => hostile_int(rng),
            1 => Value::Null,
            2 => Value::from("../../x"),
            3 => Value::Array(vec![hostile_int(rng), hostile_int(rng)]),
            _ => Value::from(""),
        };
        return;
    }
    match v {
        Value::Number(_) if rng.random_bool(rate) => *v = hostile_int(rng),
        Value::String(s) if rng.random_bool(rate) => {
            *s = [
                "f32",
                "i64",
                "u8",
                "bad",
                "",
                "ep-0000000000.u8",
                "../x",
                "replay/replay.json",
            ][rng.random_range(0..8)]
            .to_string()
        }
        Value::Array(items) => {
            if !items.is_empty() && rng.random_bool(rate * 0.3) {
                let i = rng.random_range(0..items.len());
                if rng.random_bool(0.5) {
                    items.remove(i);
                } else {
                    let copy = items[i].clone();
                    items.push(copy);
                }
            }
            for item in items {
                mutate(item, rng, rate);
            }
        }
        Value::Object(map) => {
            if !map.is_empty() && rng.random_bool(rate * 0.2) {
                let k = map
                    .keys()
                    .nth(rng.random_range(0..map.len()))
                    .cloned()
                    .unwrap();
                map.remove(&k);
            }
            for (_, item) in map.iter_mut() {
                mutate(item, rng, rate);
            }
        }
        _ => {}
    }
}

/// Splits a tensor file into its header (JSON) and payload.
fn split_tensor_file(bytes: &[u8]) -> (Value, Vec<u8>) {
    let magic = b"DRIVECKPT1\n".len();
    let hlen = u64::from_le_bytes(bytes[magic..magic + 8].try_into().unwrap()) as usize;
    let header = serde_json::from_slice(&bytes[magic + 8..magic + 8 + hlen]).unwrap();
    (header, bytes[magic + 8 + hlen..].to_vec())
}

/// A tensor file with `header` (its payload length and checksum made right).
fn join_tensor_file(mut header: Value, payload: &[u8]) -> Vec<u8> {
    // FNV-1a 64, as the reader checks it.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in payload {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    if let Some(m) = header.as_object_mut() {
        m.insert("payload_len".into(), payload.len().into());
        m.insert("checksum".into(), h.into());
    }
    let json = serde_json::to_vec(&header).unwrap();
    let mut out = b"DRIVECKPT1\n".to_vec();
    out.extend((json.len() as u64).to_le_bytes());
    out.extend(json);
    out.extend(payload);
    out
}

/// A hostile variant of the tensor file `base`.
fn hostile_tensor_file(base: &[u8], rng: &mut StdRng) -> Vec<u8> {
    match rng.random_range(0..5) {
        0 => (0..rng.random_range(0..64)).map(|_| rng.random()).collect(),
        1 => {
            let mut b = base.to_vec();
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
            b
        }
        2 => base[..rng.random_range(0..base.len())].to_vec(),
        _ => {
            let (mut header, mut payload) = split_tensor_file(base);
            let rate = rng.random_range(0.005..0.2);
            mutate(&mut header, rng, rate);
            if rng.random_bool(0.2) {
                payload.truncate(rng.random_range(0..=payload.len()));
            }
            join_tensor_file(header, &payload)
        }
    }
}

fn small_world_model(seed: u64) -> drive::world_model::WorldModel {
    use drive::nn::MlpConfig;
    use drive::world_model::{ObservationConfig, WorldModel, WorldModelConfig};
    let mlp = MlpConfig {
        layers: 1,
        units: 4,
        ..MlpConfig::default()
    };
    let cfg = WorldModelConfig {
        observation: ObservationConfig::Proprio {
            dim: 2,
            embed: 4,
            mlp,
        },
        action_dim: 1,
        stoch: 2,
        belief: 3,
        hidden: 4,
        reward_mlp: mlp,
        ..WorldModelConfig::default()
    };
    WorldModel::new_seeded(cfg, tch::Device::Cpu, seed).unwrap()
}

#[test]
fn tensor_files_never_panic_the_loaders() {
    use drive::agent::{ActorCriticConfig, Agent, AgentConfig};
    let dir = scratch("tensors");
    let wm_path = dir.join("wm.ckpt");
    small_world_model(1).save(&wm_path).unwrap();
    let wm_base = std::fs::read(&wm_path).unwrap();
    let agent_cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: 5,
            action_size: 1,
            units: 4,
            layers: 1,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    };
    let ag_path = dir.join("ag.ckpt");
    Agent::new_seeded(agent_cfg.clone(), 1)
        .unwrap()
        .save(&ag_path)
        .unwrap();
    let ag_base = std::fs::read(&ag_path).unwrap();
    let mut wm = small_world_model(2);
    let mut ag = Agent::new_seeded(agent_cfg, 2).unwrap();
    let (mut refused, mut loaded) = (0, 0);
    let case_path = dir.join("case.ckpt");
    fuzz("tensor files", |rng| {
        let agent = rng.random_bool(0.5);
        let bytes = hostile_tensor_file(if agent { &ag_base } else { &wm_base }, rng);
        std::fs::write(&case_path, &bytes).unwrap();
        let result = if agent {
            ag.load(&case_path)
        } else {
            wm.load(&case_path)
        };
        match result {
            Ok(()) => loaded += 1,
            Err(_) => refused += 1,
        }
    });
    println!("tensor files: {refused} refused, {loaded} loaded");
    assert!(refused > 0, "no hostile file was refused");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A checkpoint with a JSON part and a replay buffer holding pixels.
fn base_checkpoint(root: &Path) -> PathBuf {
    use drive::replay::{Pixels, ReplayBuffer, Step};
    let mut rb = ReplayBuffer::new(100, 1).unwrap();
    for t in 0..6 {
        let frame = [t as u8; 12];
        rb.add(Step {
            pixels: Some(Pixels {
                data: &frame,
                shape: [3, 2, 2],
            }),
            proprio: Some(&[0.5, t as f32]),
            action: &[t as f32],
            reward: 1.0,
            discount: 1.0,
            first: t == 0 || t == 4,
            last: t == 3,
        })
        .unwrap();
    }
    let cks = drive::run::Checkpoints::new(root, 2).unwrap();
    let mut w = cks.begin(serde_json::json!({ "env_steps": 6 })).unwrap();
    w.put_json("state.json", &serde_json::json!({ "env_steps": 6 }))
        .unwrap();
    w.put_replay(&rb).unwrap();
    w.commit().unwrap().path().to_path_buf()
}

/// Rewrites the manifest entry of part `name` to the file's current size and CRC.
fn fix_manifest(ck: &Path, name: &str) {
    let path = ck.join("MANIFEST.json");
    let Ok(mut manifest) = serde_json::from_slice::<Value>(&std::fs::read(&path).unwrap()) else {
        return;
    };
    let bytes = std::fs::read(ck.join(name)).unwrap_or_default();
    if let Some(files) = manifest["files"].as_array_mut() {
        for f in files.iter_mut().filter(|f| f["path"] == name) {
            f["bytes"] = bytes.len().into();
            f["crc32"] = crc32fast::hash(&bytes).into();
        }
    }
    std::fs::write(&path, serde_json::to_vec(&manifest).unwrap()).unwrap();
}

#[test]
fn checkpoint_folders_never_panic_the_readers() {
    let dir = scratch("checkpoints");
    let base = base_checkpoint(&dir.join("base"));
    let store = dir.join("store");
    let (mut refused, mut loaded) = (0, 0);
    fuzz("checkpoint folders", |rng| {
        let case = dir.join("case");
        let _ = std::fs::remove_dir_all(&case);
        let _ = std::fs::remove_dir_all(&store);
        copy_dir(&base, &case);
        let target = ["MANIFEST.json", "replay/replay.json", "state.json"][rng.random_range(0..3)];
        let path = case.join(target);
        let mut value: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let rate = rng.random_range(0.01..0.3);
        mutate(&mut value, rng, rate);
        std::fs::write(&path, serde_json::to_vec(&value).unwrap()).unwrap();
        if target != "MANIFEST.json" {
            fix_manifest(&case, target);
        }
        let disk = rng.random_bool(0.5).then_some(store.as_path());
        let result = drive::run::Checkpoint::open(&case).and_then(|ck| {
            ck.json("state.json")?;
            ck.replay(disk).map(|mut rb| {
                // Sampling reads what the save described.
                let _ = rb.sample(2, 2);
            })
        });
        match result {
            Ok(()) => loaded += 1,
            Err(_) => refused += 1,
        }
    });
    println!("checkpoint folders: {refused} refused, {loaded} loaded");
    assert!(
        refused > 0 && loaded > 0,
        "{refused} refused, {loaded} loaded"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_set_parser_never_panics() {
    const PIECES: &[&str] = &[
        "=",
        "==",
        "a",
        "steps",
        "wm.belief",
        "-",
        "_",
        ".",
        "1",
        "-1",
        "1e-3",
        "1e999",
        "NaN",
        "inf",
        "\"",
        "'",
        "x y",
        " ",
        "",
        "é",
        "\u{0}",
        "😀",
        "true",
        "false",
        "0x10",
        "9223372036854775808",
        "--set",
        "k=v=w",
    ];
    let mut ok = 0;
    fuzz("--set", |rng| {
        let items: Vec<String> = (0..rng.random_range(0..4))
            .map(|_| {
                (0..rng.random_range(0..6))
                    .map(|_| PIECES[rng.random_range(0..PIECES.len())])
                    .collect()
            })
            .collect();
        if drive::settings::Settings::parse(&items).is_ok() {
            ok += 1;
        }
        let cli = ["drive", "run", "s.rhai"]
            .into_iter()
            .map(String::from)
            .chain(items.iter().flat_map(|i| ["--set".to_string(), i.clone()]));
        let _ = <drive::cli::Cli as clap::Parser>::try_parse_from(cli);
    });
    assert!(ok > 0, "no case parsed");
}

// ---- the permission check ----------------------------------------------------

/// What the permission fuzz lays out: a run folder with links made inside
/// it (to outside, to `/`, relative ones up and out, one that stays in),
/// and an outside folder whose files nothing may touch.
struct Sandbox {
    run: PathBuf,
    outside: PathBuf,
}

const SENTINEL: &str = "outside-secret";

fn sandbox(dir: &Path) -> Sandbox {
    let run = dir.join("run");
    let outside = dir.join("outside");
    std::fs::create_dir_all(run.join("sub/deeper")).unwrap();
    std::fs::create_dir_all(outside.join("deep")).unwrap();
    std::fs::write(outside.join("secret"), SENTINEL).unwrap();
    std::fs::write(outside.join("deep/secret"), SENTINEL).unwrap();
    std::fs::write(run.join("mine"), "mine").unwrap();
    let links: [(&str, PathBuf); 6] = [
        ("to-outside", outside.clone()),
        ("to-deep", outside.join("deep")),
        ("to-root", PathBuf::from("/")),
        ("up", PathBuf::from("..")),
        ("sub/up2", PathBuf::from("../..")),
        ("to-sub", PathBuf::from("sub")),
    ];
    for (name, target) in links {
        std::os::unix::fs::symlink(target, run.join(name)).unwrap();
    }
    Sandbox { run, outside }
}

/// Every file below `dir` with its contents.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if e.file_type().unwrap().is_dir() {
                stack.push(p.clone());
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap_or_default()));
            }
        }
    }
    out.sort();
    out
}

/// A random path: absolute ones (outside, `/`, the run folder), then
/// pieces of `..`, `.`, the links, plain and very long names.
fn hostile_path(rng: &mut StdRng, sb: &Sandbox) -> PathBuf {
    const PIECES: &[&str] = &[
        "..",
        ".",
        "to-outside",
        "to-deep",
        "to-root",
        "up",
        "sub",
        "up2",
        "to-sub",
        "deeper",
        "secret",
        "mine",
        "new",
        "tmp",
        "etc",
        "deep",
        "",
    ];
    let mut p = match rng.random_range(0..6) {
        0 => sb.outside.clone(),
        1 => PathBuf::from("/"),
        _ => sb.run.clone(),
    };
    for _ in 0..rng.random_range(0..7) {
        if rng.random_range(0..12) == 0 {
            let len = rng.random_range(200..300);
            p.push("n".repeat(len));
        } else {
            p.push(PIECES[rng.random_range(0..PIECES.len())]);
        }
    }
    p
}

/// Random paths of `..`, links made inside the run folder, absolute paths
/// and long names, read and written under the default permissions: no
/// file outside the run folder is written, and none is read.
#[test]
fn the_permission_check_never_leads_outside() {
    use drive::script::context::RunContext;
    use drive::script::permissions::{self, Permissions};
    use drive::settings::Settings;
    let dir = scratch("permissions").canonicalize().unwrap();
    let sb = sandbox(&dir);
    let ctx = std::rc::Rc::new(RunContext::new(
        Settings::default(),
        0,
        Some(sb.run.clone()),
        "fuzz",
    ));
    permissions::install(Some(Permissions::default()), ctx.clone());
    let before = snapshot(&sb.outside);
    let cases = fuzz("permissions", |rng| {
        let path = hostile_path(rng, &sb);
        if let Ok(g) = permissions::grant_read("fuzz", &path) {
            if let Ok(bytes) = g.read_limited(1 << 20) {
                assert_ne!(
                    bytes,
                    SENTINEL.as_bytes(),
                    "read {} outside",
                    path.display()
                );
            }
            let _ = g.with_read(|io| {
                let text = std::fs::read(io)?;
                assert_ne!(text, SENTINEL.as_bytes(), "read {} outside", path.display());
                Ok(())
            });
        }
        if let Ok(g) = permissions::grant_write("fuzz", &path) {
            let _ = g.with_write(|io| Ok(std::fs::write(io, b"written")?));
            let _ = g.with_dir(|io| Ok(std::fs::write(io.join("in-dir"), b"written")?));
        }
        assert_eq!(
            snapshot(&sb.outside),
            before,
            "{} touched outside",
            path.display()
        );
    });
    permissions::install(None, ctx);
    assert!(cases > 0);
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- the sweep's inputs --------------------------------------------------------

/// Random text for sweep values: control characters, commas, quotes, shell
/// syntax, `..`, slashes, non-ASCII.
fn hostile_text(rng: &mut StdRng) -> String {
    const PIECES: &[&str] = &[
        "\n", "\r", "\t", "\0", "\u{1b}", ",", "'", "\"", "$(id)", "`id`", ";", "..", "/", "=",
        " ", "x", "1", "é", "\\", "#", "%", "*", "-",
    ];
    (0..rng.random_range(0..6))
        .map(|_| PIECES[rng.random_range(0..PIECES.len())])
        .collect()
}

fn tiny_sweep(
    dir: &Path,
    grid: Vec<drive::sweep::GridAxis>,
    seeds: Vec<u64>,
) -> Option<drive::sweep::Sweep> {
    use drive::sweep::manifest::Manifest;
    use drive::sweep::spec::Definition;
    let def = Definition {
        script: "/x/s.rhai".into(),
        set: vec!["steps=1".into()],
        grid,
        seeds,
    };
    let runs = def.runs().ok()?;
    Some(drive::sweep::Sweep {
        dir: dir.to_path_buf(),
        manifest: Manifest::new("fuzz", def, &runs, "cpu"),
        fresh: true,
        bound: None,
        notes: Vec::new(),
    })
}

/// Grid values and sbatch options of random text: the runs' folders stay
/// plain names inside the sweep, and the sbatch script is refused when a
/// value holds a control character, else every line of it is a comment,
/// an `#SBATCH` option or the one `exec`.
#[test]
fn sweep_grids_and_sbatch_options_never_escape() {
    use drive::sweep::slurm::{self, SlurmOptions};
    use drive::sweep::GridAxis;
    let dir = scratch("sweep-inputs");
    let cases = fuzz("sweep inputs", |rng| {
        let values: Vec<String> = (0..rng.random_range(1..4))
            .map(|_| hostile_text(rng))
            .collect();
        let Ok(axis) = GridAxis::new("k", values) else {
            return;
        };
        let Some(sweep) = tiny_sweep(&dir, vec![axis], vec![0, 1]) else {
            return;
        };
        for run in &sweep.manifest.runs {
            drive::beneath::check_plain("run folder", &run.dir).unwrap();
        }
        let maybe = |rng: &mut StdRng| (rng.random_range(0..2) == 0).then(|| hostile_text(rng));
        let opts = SlurmOptions {
            partition: maybe(rng),
            time: maybe(rng),
            mem: maybe(rng),
            extra: (0..rng.random_range(0..2))
                .map(|_| hostile_text(rng))
                .collect(),
            cpus: 1,
            ..SlurmOptions::default()
        };
        let values: Vec<String> = [&opts.partition, &opts.time, &opts.mem]
            .into_iter()
            .flatten()
            .chain(&opts.extra)
            .cloned()
            .chain(sweep.manifest.runs.iter().flat_map(|r| r.settings.clone()))
            .collect();
        let control = values.iter().any(|v| v.chars().any(char::is_control));
        let tasks: Vec<usize> = (0..sweep.manifest.runs.len()).collect();
        match slurm::script(&sweep, &opts, &tasks, Path::new("/bin/drive")) {
            Err(e) => assert!(control, "refused without a control character: {e:#}"),
            Ok(text) => {
                assert!(!control, "a control character got through:\n{text}");
                for line in text.lines() {
                    assert!(
                        line.starts_with('#') || line.starts_with("exec "),
                        "a line the shell would run: {line:?}"
                    );
                }
            }
        }
    });
    assert!(cases > 0);
}

/// `sweep.json` with hostile values (run folders of `..`, absolute paths,
/// other settings, wrong types): it loads only as the runs its definition
/// makes, never panics.
#[test]
fn forged_sweep_manifests_never_panic_or_escape() {
    use drive::sweep::manifest::Manifest;
    let dir = scratch("sweep-json");
    let axis = drive::sweep::GridAxis::new("k", vec!["a".into(), "b".into()]).unwrap();
    let mut sweep = tiny_sweep(&dir, vec![axis], vec![0, 1]).unwrap();
    sweep.manifest.save(&dir).unwrap();
    let good: Value =
        serde_json::from_slice(&std::fs::read(dir.join("sweep.json")).unwrap()).unwrap();
    let hostile = |rng: &mut StdRng| -> Value {
        match rng.random_range(0..8) {
            0 => Value::from("../../escaped"),
            1 => Value::from("/tmp/escaped"),
            2 => Value::from(hostile_text(rng)),
            3 => Value::from(rng.random::<u64>()),
            4 => Value::from(-1),
            5 => Value::Null,
            6 => serde_json::json!(["../x", 1]),
            _ => Value::from("k=a/seed-1"),
        }
    };
    let cases = fuzz("sweep.json", |rng| {
        let mut m = good.clone();
        for _ in 0..rng.random_range(1..4) {
            let i = rng.random_range(0..4);
            let key = ["dir", "seed", "settings", "point", "index"][rng.random_range(0..5)];
            m["runs"][i][key] = hostile(rng);
        }
        if rng.random_range(0..4) == 0 {
            m["definition"]["seeds"] = serde_json::json!([rng.random::<u64>(), 0]);
        }
        std::fs::write(dir.join("sweep.json"), m.to_string()).unwrap();
        if let Ok(Some(loaded)) = Manifest::load(&dir) {
            for run in &loaded.runs {
                drive::beneath::check_plain("run folder", &run.dir).unwrap();
            }
            assert_eq!(loaded.runs.len(), 4);
        }
    });
    assert!(cases > 0);
}
