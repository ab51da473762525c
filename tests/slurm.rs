//! `drive sweep --slurm` on a real Slurm: a one-node cluster (munged,
//! slurmctld, slurmd) from a generated slurm.conf in a temporary folder,
//! run as this user with no systemd. A sweep of 4 tiny runs is submitted as
//! one job array; one task is requeued mid-way (`scontrol requeue`, as a
//! preemption does) and one is told its time limit is near (SIGUSR1 to the
//! batch step, as `--signal=B:USR1@secs` does); both resume from their
//! checkpoints. Every run ends with the metrics of an uninterrupted local
//! run of its settings, bitwise apart from the timing keys.
//!
//! Needs Debian's `slurm-wlm` and `munge` (tools/setup.sh installs them).
//! Without them the test fails, loudly: it is never skipped.

mod child;
mod train;

use child::text;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};
use train::{metrics, repo, reproducible, TINY};

const TOOLS: &[&str] = &[
    "munged",
    "slurmctld",
    "slurmd",
    "sbatch",
    "squeue",
    "scontrol",
    "scancel",
    "sinfo",
];

/// Where `tool` is: on PATH, or in /usr/sbin (the daemons, off a user's PATH).
fn find_tool(tool: &str) -> Option<PathBuf> {
    let paths = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&paths)
        .chain([PathBuf::from("/usr/sbin"), PathBuf::from("/sbin")])
        .map(|d| d.join(tool))
        .find(|p| p.is_file())
}

/// A free TCP port on this machine (bound, then released).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The daemons of a private one-node cluster; dropping it cancels its jobs
/// and stops each daemon it started, by PID (also when the test fails).
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    /// Writes slurm.conf and the munge key under `dir`; starts nothing.
    fn configure(dir: &Path) -> Cluster {
        for sub in [
            "etc",
            "munge-key",
            "munge-sock",
            "state",
            "spool",
            "log",
            "run",
        ] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
        }
        use std::os::unix::fs::PermissionsExt as _;
        let key_dir = dir.join("munge-key");
        std::fs::set_permissions(&key_dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        let mut key = vec![0u8; 1024];
        std::fs::File::open("/dev/urandom")
            .unwrap()
            .read_exact(&mut key)
            .unwrap();
        let key_path = key_dir.join("munge.key");
        std::fs::write(&key_path, &key).unwrap();
        std::fs::set_permissions(&key_path, std::fs::Permissions::from_mode(0o400)).unwrap();
        std::fs::set_permissions(
            dir.join("munge-sock"),
            std::fs::Permissions::from_mode(0o755),
        )
        .unwrap();
        let host = text(&Command::new("hostname").arg("-s").output().unwrap().stdout)
            .trim()
            .to_string();
        assert!(!host.is_empty(), "hostname -s printed nothing");
        let (ctld_port, d_port) = (free_port(), free_port());
        let d = dir.display();
        let conf = format!(
            "ClusterName=drivetest{pid}
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={d}/munge-sock/munge.socket
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/run/slurmctld.pid
SlurmdPidFile={d}/run/slurmd.pid
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MessageTimeout=5
KillWait=30
NodeName={host} NodeAddr=127.0.0.1 CPUs=2 RealMemory=2000 State=UNKNOWN
PartitionName=debug Nodes={host} Default=YES MaxTime=INFINITE State=UP
",
            pid = std::process::id()
        );
        let conf_path = dir.join("etc/slurm.conf");
        std::fs::write(&conf_path, conf).unwrap();
        Cluster {
            dir: dir.to_path_buf(),
            conf: conf_path,
            daemons: Vec::new(),
        }
    }

    /// A Slurm client command against this cluster.
    fn tool(&self, name: &str) -> Command {
        let mut c = Command::new(find_tool(name).unwrap_or_else(|| name.into()));
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn run(&self, name: &str, args: &[&str]) -> Output {
        self.tool(name).args(args).output().unwrap()
    }

    fn spawn(&mut self, name: &'static str, args: &[String]) {
        let log = std::fs::File::create(self.dir.join(format!("log/{name}.out"))).unwrap();
        let child = self
            .tool(name)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::from(log.try_clone().unwrap()))
            .stderr(Stdio::from(log))
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.daemons.push((name, child));
    }

    fn log(&self, name: &str) -> String {
        let read = |f: String| std::fs::read_to_string(self.dir.join(f)).unwrap_or_default();
        format!(
            "{}{}",
            read(format!("log/{name}.out")),
            read(format!("log/{name}.log"))
        )
    }

    /// Starts munged, slurmctld and slurmd in the foreground, as children,
    /// and waits until the node is idle.
    fn start(&mut self) {
        let d = self.dir.display().to_string();
        self.spawn(
            "munged",
            &[
                "--foreground".into(),
                "--force".into(),
                format!("--socket={d}/munge-sock/munge.socket"),
                format!("--key-file={d}/munge-key/munge.key"),
                format!("--pid-file={d}/run/munged.pid"),
                format!("--log-file={d}/log/munged.log"),
                format!("--seed-file={d}/munge-key/munged.seed"),
            ],
        );
        wait_for("munged's socket", 20, || {
            self.dir.join("munge-sock/munge.socket").exists()
        })
        .unwrap_or_else(|e| panic!("{e}\n{}", self.log("munged")));
        let conf = self.conf.display().to_string();
        self.spawn("slurmctld", &["-D".into(), "-f".into(), conf.clone()]);
        wait_for("slurmctld", 30, || {
            text(&self.run("scontrol", &["ping"]).stdout).contains("is UP")
        })
        .unwrap_or_else(|e| panic!("{e}\n{}", self.log("slurmctld")));
        let host = text(&Command::new("hostname").arg("-s").output().unwrap().stdout)
            .trim()
            .to_string();
        self.spawn(
            "slurmd",
            &["-D".into(), "-f".into(), conf, "-N".into(), host],
        );
        wait_for("the node to be idle", 30, || {
            text(&self.run("sinfo", &["-h", "-o", "%T"]).stdout)
                .trim()
                .starts_with("idle")
        })
        .unwrap_or_else(|e| panic!("{e}\n{}", self.log("slurmd")));
    }

    /// squeue's `state` of array task `job` (empty once it left the queue).
    fn task_state(&self, job: &str) -> String {
        text(&self.run("squeue", &["-h", "-j", job, "-o", "%T"]).stdout)
            .trim()
            .to_string()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if !self.daemons.is_empty() {
            let _ = self.run("scancel", &["--user=root"]);
            let _ = wait_for("the jobs to end", 40, || {
                text(&self.run("squeue", &["-h"]).stdout).trim().is_empty()
            });
        }
        for (name, child) in self.daemons.iter_mut().rev() {
            // SAFETY: kill(2) on the PID of a child we started.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(10);
            while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            if child.try_wait().ok().flatten().is_none() {
                eprintln!("{name} ignored SIGTERM; killing it");
                let _ = child.kill();
            }
            let _ = child.wait();
        }
    }
}

/// Polls `ready` every 50 ms for up to `secs` seconds.
fn wait_for(what: &str, secs: u64, mut ready: impl FnMut() -> bool) -> Result<(), String> {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < deadline {
        if ready() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(format!("timed out after {secs} s waiting for {what}"))
}

fn train_records(root: &Path) -> usize {
    std::fs::read_to_string(root.join("metrics.jsonl"))
        .unwrap_or_default()
        .matches("\"kind\":\"train\"")
        .count()
}

fn quick() -> String {
    repo().join("scripts/quick.rhai").display().to_string()
}

/// The sweep's arguments: TINY settings with longer runs, so that a task
/// can be stopped mid-way, on the CPU.
fn sweep_args() -> Vec<String> {
    let mut args = vec![
        "sweep".to_string(),
        quick(),
        "--name".into(),
        "cluster".into(),
        "--grid".into(),
        "task=cartpole-balance,pendulum-swingup".into(),
        "--seeds".into(),
        "0..2".into(),
        "--device".into(),
        "cpu".into(),
        "--slurm".into(),
        "--cpus".into(),
        "1".into(),
        "--time".into(),
        "10:00".into(),
        "--signal-secs".into(),
        "60".into(),
    ];
    for s in TINY
        .iter()
        .filter(|s| !s.starts_with("task=") && !s.starts_with("steps="))
    {
        args.push("--set".into());
        args.push(s.to_string());
    }
    args.push("--set".into());
    args.push("steps=2000".into());
    args
}

fn drive(cluster: &Cluster, cwd: &Path, args: &[String]) -> Output {
    child::drive_command(cwd)
        .args(args)
        .env("SLURM_CONF", &cluster.conf)
        .output()
        .expect("run the drive binary")
}

#[test]
fn a_sweep_on_slurm_survives_requeue_and_the_time_limit() {
    let missing: Vec<&str> = TOOLS
        .iter()
        .copied()
        .filter(|t| find_tool(t).is_none())
        .collect();
    assert!(
        missing.is_empty(),
        "Slurm is not installed here (missing {missing:?}): run tools/setup.sh, which installs \
         Debian's slurm-wlm and munge (apt-get install slurm-wlm munge)"
    );
    let dir = std::env::temp_dir().join(format!("drive-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let work = dir.join("work");
    std::fs::create_dir_all(&work).unwrap();
    let mut cluster = Cluster::configure(&dir.join("cluster"));

    // No controller yet: a clear error, and nothing written.
    let out = drive(&cluster, &work, &sweep_args());
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("Slurm is not reachable"), "{stderr}");
    assert!(stderr.contains("DOWN"), "{stderr}");
    assert!(!work.join("runs/cluster/sweep.json").exists());

    cluster.start();
    let out = drive(&cluster, &work, &sweep_args());
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("submitted job array"), "{stdout}");
    let sweep = work.join("runs/cluster");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sweep.join("sweep.json")).unwrap()).unwrap();
    let job = manifest["slurm"][0]["job_id"].as_str().unwrap().to_string();
    assert_eq!(
        manifest["slurm"][0]["tasks"],
        serde_json::json!([0, 1, 2, 3])
    );
    let runs = manifest["runs"].as_array().unwrap().clone();
    let root = |i: usize| sweep.join(runs[i]["dir"].as_str().unwrap());
    let script = std::fs::read_to_string(manifest["slurm"][0]["script"].as_str().unwrap()).unwrap();
    assert!(script.contains("#SBATCH --signal=B:USR1@60"), "{script}");
    assert!(script.contains("#SBATCH --requeue"), "{script}");

    // While the array is queued or running: a second submission leaves its
    // runs to it, and a local sweep of the same runs refuses to start.
    let again = drive(&cluster, &work, &sweep_args());
    let stdout = text(&again.stdout);
    assert!(again.status.success(), "{stdout}\n{}", text(&again.stderr));
    assert!(
        stdout.contains("still queued or running on Slurm, left to their jobs"),
        "{stdout}"
    );
    assert!(!stdout.contains("submitted"), "{stdout}");
    let mut local = sweep_args();
    local.retain(|a| a != "--slurm");
    let t = local.iter().position(|a| a == "--time").unwrap();
    local.drain(t..t + 2);
    let out = drive(&cluster, &work, &local);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("has runs queued or running on Slurm"),
        "{stderr}"
    );

    // Run 1: requeued mid-way, as a preemption would be. Slurm sends SIGTERM
    // to every process of the job; the run saves and stops.
    let stop_midway = |i: usize, what: &str, how: &dyn Fn(&str)| {
        let task = format!("{job}_{i}");
        wait_for(
            &format!("run {i} to pass its first checkpoint"),
            180,
            || train_records(&root(i)) >= 3,
        )
        .unwrap_or_else(|e| panic!("{e}\n{}", cluster.log("slurmctld")));
        assert!(
            !root(i).join("done.json").exists(),
            "run {i} finished before it could be {what}"
        );
        how(&task);
        // A requeued task waits (BeginTime, two minutes here) before it may
        // start again; let it go now. (Should it have restarted already, fine.)
        let restarted = || {
            std::fs::read_to_string(sweep.join(format!("slurm/{task}.out")))
                .unwrap_or_default()
                .contains(", restart 1: ")
        };
        wait_for(&format!("{task} to be requeued"), 60, || {
            cluster.task_state(&task) == "PENDING" || restarted()
        })
        .unwrap_or_else(|e| panic!("{e}: {}", cluster.task_state(&task)));
        if !restarted() {
            let up = cluster.run(
                "scontrol",
                &["update", &format!("JobId={task}"), "StartTime=now"],
            );
            assert!(up.status.success() || restarted(), "{}", text(&up.stderr));
        }
    };
    stop_midway(1, "requeued", &|task| {
        let r = cluster.run("scontrol", &["requeue", task]);
        assert!(r.status.success(), "scontrol requeue: {}", text(&r.stderr));
    });
    // Run 2: SIGUSR1 to the batch step only, as `--signal=B:USR1@60` sends
    // it 60 s before the time limit; the task runner stops the run and
    // requeues its own task.
    stop_midway(2, "told of its time limit", &|task| {
        let r = cluster.run("scancel", &["--signal=USR1", "--batch", task]);
        assert!(
            r.status.success(),
            "scancel --signal=USR1: {}",
            text(&r.stderr)
        );
    });

    wait_for("every run to finish", 300, || {
        (0..4).all(|i| root(i).join("done.json").is_file())
    })
    .unwrap_or_else(|e| {
        let status = drive(
            &cluster,
            &work,
            &["sweep".into(), "status".into(), sweep.display().to_string()],
        );
        panic!("{e}\n{}", text(&status.stdout))
    });
    wait_for("the job array to leave the queue", 60, || {
        cluster.task_state(&job).is_empty()
    })
    .unwrap();

    let log = |i: usize| {
        std::fs::read_to_string(sweep.join(format!("slurm/{job}_{i}.out"))).unwrap_or_default()
    };
    for i in [1, 2] {
        let l = log(i);
        assert!(l.contains("interrupted: saved at"), "run {i}:\n{l}");
        assert!(l.contains(", restart 1: "), "run {i}:\n{l}");
        assert!(l.contains(" resuming "), "run {i}:\n{l}");
        assert!(
            l.contains(&format!("drive sweep run-task: run {i} finished (exit 0)")),
            "run {i}:\n{l}"
        );
    }
    assert!(log(1).contains("DUE TO JOB REQUEUE"), "{}", log(1));
    assert!(log(2).contains("the time limit is near"), "{}", log(2));
    assert!(log(2).contains(&format!("requeued {job}_2")), "{}", log(2));
    for i in [0, 3] {
        assert!(
            !log(i).contains(" resuming "),
            "run {i} was not stopped:\n{}",
            log(i)
        );
    }

    // Every run, stopped or not, ends as an uninterrupted local run of its settings.
    for (i, run) in runs.iter().enumerate() {
        let reference = dir.join(format!("reference-{i}"));
        let args = child::run_args(&quick(), run, &reference, &[]);
        let out = drive(&cluster, &work, &args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert_eq!(
            reproducible(&metrics(&root(i))),
            reproducible(&metrics(&reference)),
            "run {i} on Slurm differs from an uninterrupted run"
        );
    }

    // Status from the run folders and squeue (sacct has no accounting here).
    let status = drive(
        &cluster,
        &work,
        &["sweep".into(), "status".into(), sweep.display().to_string()],
    );
    let s = text(&status.stdout);
    assert!(status.status.success(), "{}", text(&status.stderr));
    assert!(s.contains("4 runs, 4 finished"), "{s}");
    assert!(s.contains("note: sacct:"), "{s}");
    assert_eq!(s.matches("finished (2000 env steps)").count(), 4, "{s}");
    // Submitting the finished sweep again submits nothing.
    let again = drive(&cluster, &work, &sweep_args());
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert!(text(&again.stdout).contains("all 4 runs are finished; nothing to submit"));

    drop(cluster);
    let _ = std::fs::remove_dir_all(&dir);
}
