//! A vector of environments stepped in parallel on a small pool of
//! threads, for collection and evaluation.
//!
//! Each worker thread builds and owns its environments for their whole
//! life: a headless renderer's GL context stays current on the thread that
//! made it, so environments never move between threads once built (short
//! scoped threads would rebuild every renderer on every step). Environment
//! `i` always lives on worker `i % threads` and every environment has its
//! own seeded generator, so the results are exactly those of stepping the
//! environments one after another, whatever the thread count.

use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;

use anyhow::{anyhow, bail, Context, Result};

use super::dmc::{self, DmcOptions};
use super::{ActionSpec, Env, TimeStep};

/// What a worker is asked to do with each of its environments.
enum Command {
    Reset,
    /// One action per environment of the worker, in its order.
    Step(Vec<Vec<f64>>),
    /// A frame of every environment (`width`, `height`, `camera`).
    Render(usize, usize, i64),
}

enum Reply {
    Steps(Vec<TimeStep>),
    Frames(Vec<super::Frame>),
}

struct Worker {
    /// Indices of the environments this worker owns, ascending.
    envs: Vec<usize>,
    commands: Sender<Command>,
    replies: Receiver<Result<Reply>>,
    handle: Option<JoinHandle<()>>,
}

/// Builds environment `i` (on the worker thread that will own it).
pub type Factory<E> = Arc<dyn Fn(usize) -> Result<E> + Send + Sync>;

/// `n` environments of one kind, stepped in parallel.
pub struct VecEnv {
    name: String,
    n: usize,
    action_spec: ActionSpec,
    observation_fields: Vec<(String, Vec<usize>)>,
    workers: Vec<Worker>,
}

/// Something a [`VecEnv`] can hold: an [`Env`] that can also render.
pub trait VecMember: Env + 'static {
    fn render_frame(&mut self, width: usize, height: usize, camera: i64) -> Result<super::Frame>;
}

impl VecMember for dmc::DmcEnv {
    fn render_frame(&mut self, width: usize, height: usize, camera: i64) -> Result<super::Frame> {
        self.render(width, height, camera)
    }
}

impl VecEnv {
    /// `n` copies of a suite task; environment `i` is seeded `options.seed + i`.
    /// `threads` = 0 picks `min(n, available cores)`.
    pub fn dmc(name: &str, n: usize, options: DmcOptions, threads: usize) -> Result<Self> {
        // Fail fast (and with the list of names) before starting threads.
        if !dmc::tasks().contains(&name) {
            dmc::build_task(name)?;
        }
        let task = name.to_string();
        let factory: Factory<dmc::DmcEnv> = Arc::new(move |i| {
            let opts = DmcOptions {
                seed: options.seed.wrapping_add(i as u64),
                ..options.clone()
            };
            dmc::make(&task, opts)
        });
        Self::new(n, threads, factory)
    }

    /// `n` environments built by `factory(i)`, `threads` workers (0 picks
    /// `min(n, available cores)`).
    pub fn new<E: VecMember>(n: usize, threads: usize, factory: Factory<E>) -> Result<Self> {
        if n == 0 {
            bail!("a vector of environments needs at least one environment (n = 0)");
        }
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |p| p.get())
        } else {
            threads
        }
        .min(n);
        let mut workers = Vec::with_capacity(threads);
        let (spec_tx, spec_rx) = channel();
        for w in 0..threads {
            let envs: Vec<usize> = (w..n).step_by(threads).collect();
            let (cmd_tx, cmd_rx) = channel::<Command>();
            let (rep_tx, rep_rx) = channel::<Result<Reply>>();
            let factory = factory.clone();
            let mine = envs.clone();
            let spec_tx = spec_tx.clone();
            let handle = std::thread::Builder::new()
                .name(format!("drive-env-{w}"))
                .spawn(move || worker_main(mine, factory, cmd_rx, rep_tx, spec_tx))
                .context("starting an environment worker thread")?;
            workers.push(Worker {
                envs,
                commands: cmd_tx,
                replies: rep_rx,
                handle: Some(handle),
            });
        }
        drop(spec_tx);
        let mut first = None;
        for _ in 0..threads {
            let built = spec_rx
                .recv()
                .map_err(|_| anyhow!("an environment worker stopped while building"))?;
            let (w, spec) = built?;
            if w == 0 {
                first = Some(spec);
            }
        }
        let (name, action_spec, observation_fields) =
            first.ok_or_else(|| anyhow!("worker 0 reported no environment"))?;
        Ok(VecEnv {
            name,
            n,
            action_spec,
            observation_fields,
            workers,
        })
    }

    pub fn len(&self) -> usize {
        self.n
    }
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn action_spec(&self) -> &ActionSpec {
        &self.action_spec
    }
    pub fn observation_fields(&self) -> &[(String, Vec<usize>)] {
        &self.observation_fields
    }
    pub fn threads(&self) -> usize {
        self.workers.len()
    }

    /// Resets every environment; time steps in environment order.
    pub fn reset(&mut self) -> Result<Vec<TimeStep>> {
        for w in &self.workers {
            send(w, Command::Reset)?;
        }
        self.gather_steps()
    }

    /// Steps environment `i` with `actions[i]`. As for one environment, an
    /// environment whose last step ended an episode starts a new one.
    pub fn step(&mut self, actions: &[Vec<f64>]) -> Result<Vec<TimeStep>> {
        if actions.len() != self.n {
            bail!(
                "{}: got {} actions for {} environments (expected one row per environment)",
                self.name,
                actions.len(),
                self.n
            );
        }
        let dim = self.action_spec.dim();
        if let Some((i, a)) = actions.iter().enumerate().find(|(_, a)| a.len() != dim) {
            bail!(
                "{}: action {i} has {} values, expected {dim} (action_dim)",
                self.name,
                a.len()
            );
        }
        // Checked here too so that a bad row leaves every environment unstepped.
        for (i, a) in actions.iter().enumerate() {
            if let Some(j) = a.iter().position(|x| !x.is_finite()) {
                bail!(
                    "{}: action {i}[{j}] = {} is not finite; actions must be real numbers",
                    self.name,
                    a[j]
                );
            }
        }
        for w in &self.workers {
            let mine = w.envs.iter().map(|&i| actions[i].clone()).collect();
            send(w, Command::Step(mine))?;
        }
        self.gather_steps()
    }

    /// A frame of every environment, in environment order.
    pub fn render(
        &mut self,
        width: usize,
        height: usize,
        camera: i64,
    ) -> Result<Vec<super::Frame>> {
        for w in &self.workers {
            send(w, Command::Render(width, height, camera))?;
        }
        self.gather(|reply| match reply {
            Reply::Frames(frames) => Some(frames),
            Reply::Steps(_) => None,
        })
    }

    /// Collects one reply from every worker (all of them, even after an
    /// error, so no reply is left queued for the next call).
    fn gather_steps(&mut self) -> Result<Vec<TimeStep>> {
        self.gather(|reply| match reply {
            Reply::Steps(steps) => Some(steps),
            Reply::Frames(_) => None,
        })
    }

    /// Collects one reply from every worker, even after an error, and puts
    /// each environment's item in its slot; `expected` picks the reply kind
    /// asked for (`None`: a worker replied out of turn).
    fn gather<T>(&mut self, expected: impl Fn(Reply) -> Option<Vec<T>>) -> Result<Vec<T>> {
        let mut out: Vec<Option<T>> = (0..self.n).map(|_| None).collect();
        let mut first_err = None;
        for w in &self.workers {
            match recv(w).map(&expected) {
                Ok(Some(items)) => {
                    for (&i, item) in w.envs.iter().zip(items) {
                        out[i] = Some(item);
                    }
                }
                Ok(None) => first_err = first_err.or(Some(anyhow!("worker replied out of turn"))),
                Err(e) => first_err = first_err.or(Some(e)),
            }
        }
        if let Some(e) = first_err {
            return Err(e);
        }
        Ok(out
            .into_iter()
            .map(|item| item.expect("every environment replied"))
            .collect())
    }
}

fn send(w: &Worker, cmd: Command) -> Result<()> {
    w.commands
        .send(cmd)
        .map_err(|_| anyhow!("an environment worker thread has stopped"))
}

fn recv(w: &Worker) -> Result<Reply> {
    w.replies
        .recv()
        .map_err(|_| anyhow!("an environment worker thread has stopped (it may have panicked)"))?
}

type Spec = (String, ActionSpec, Vec<(String, Vec<usize>)>);

fn worker_main<E: VecMember>(
    indices: Vec<usize>,
    factory: Factory<E>,
    commands: Receiver<Command>,
    replies: Sender<Result<Reply>>,
    spec: Sender<Result<(usize, Spec)>>,
) {
    let worker = indices[0];
    let built: Result<Vec<E>> = indices
        .iter()
        .map(|&i| factory(i).with_context(|| format!("building environment {i}")))
        .collect();
    let mut envs = match built {
        Ok(envs) => {
            let e = &envs[0];
            let s = (
                e.name().to_string(),
                e.action_spec(),
                e.observation_fields(),
            );
            let _ = spec.send(Ok((worker, s)));
            envs
        }
        Err(e) => {
            let _ = spec.send(Err(e));
            return;
        }
    };
    drop(spec);
    while let Ok(cmd) = commands.recv() {
        let reply = match cmd {
            Command::Reset => envs
                .iter_mut()
                .zip(&indices)
                .map(|(e, i)| {
                    e.reset()
                        .with_context(|| format!("resetting environment {i}"))
                })
                .collect::<Result<Vec<_>>>()
                .map(Reply::Steps),
            Command::Step(actions) => envs
                .iter_mut()
                .zip(&indices)
                .zip(&actions)
                .map(|((e, i), a)| {
                    e.step(a)
                        .with_context(|| format!("stepping environment {i}"))
                })
                .collect::<Result<Vec<_>>>()
                .map(Reply::Steps),
            Command::Render(w, h, c) => envs
                .iter_mut()
                .zip(&indices)
                .map(|(e, i)| {
                    e.render_frame(w, h, c)
                        .with_context(|| format!("rendering environment {i}"))
                })
                .collect::<Result<Vec<_>>>()
                .map(Reply::Frames),
        };
        if replies.send(reply).is_err() {
            break;
        }
    }
    // `envs` (and their renderers) drop here, on the thread that made them.
}

impl Drop for VecEnv {
    fn drop(&mut self) {
        for w in &mut self.workers {
            // Closing the command channel ends the worker's loop.
            let (dead, _) = channel();
            drop(std::mem::replace(&mut w.commands, dead));
            if let Some(h) = w.handle.take() {
                let _ = h.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::dmc::ObsMode;

    fn opts(seed: u64) -> DmcOptions {
        DmcOptions {
            obs: ObsMode::Dict,
            seed,
            ..Default::default()
        }
    }

    #[test]
    fn rejects_bad_sizes() {
        assert!(VecEnv::dmc("cartpole-balance", 0, opts(0), 0).is_err());
        let err = VecEnv::dmc("nope", 2, opts(0), 0)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("available tasks"), "{err}");
        let mut v = VecEnv::dmc("cartpole-balance", 3, opts(0), 2).unwrap();
        v.reset().unwrap();
        let err = v.step(&[vec![0.0], vec![0.0]]).unwrap_err().to_string();
        assert!(err.contains("2 actions for 3"), "{err}");
        let err = v
            .step(&[vec![0.0], vec![0.0, 1.0], vec![0.0]])
            .unwrap_err()
            .to_string();
        assert!(err.contains("action 1 has 2 values, expected 1"), "{err}");
        let err = v.step(&[vec![0.0], vec![f64::NAN], vec![0.0]]).unwrap_err();
        assert!(format!("{err:#}").contains("not finite"), "{err:#}");
        // The vector stays usable after an error.
        assert_eq!(v.step(&[vec![0.0], vec![0.0], vec![0.0]]).unwrap().len(), 3);
    }
}
