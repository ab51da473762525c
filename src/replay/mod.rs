//! The replay buffer: a FIFO of whole episodes, counted in steps, from which
//! the learner samples `B x L` windows that never cross an episode boundary.
//!
//! Step convention (the one DreamerV3's replay uses): step `t` of an episode
//! holds the observation `o_t`, the action `a_{t-1}` that led to it, the
//! reward `r_t` and discount `d_t` received on arriving there. Step 0 (the
//! reset) has a zero action, reward 0 and discount 1. So every observation of
//! an episode, the first and the last included, is stored exactly once and
//! nothing is duplicated at the seam between episodes.
//!
//! Memory per step: `C*H*W` bytes of uint8 pixels (12288 for 64x64x3) plus
//! `4*(A + 2 + D)` bytes for the action, reward, discount and an optional
//! `D`-dim proprio vector. With the disk store the pixels live in one file
//! per episode and only the small arrays stay in memory.
//!
//! Batches are batch-major `[B, L, ..]` ([`Batch`], the one batch type from
//! here to the world model). Pixels stay uint8 in them; the world model
//! converts them to float (`x/255 - 0.5`) once per batch.

pub mod persist;
pub mod rng;
mod store;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};

pub use rng::SplitMix64;
use store::{DiskStore, EpisodePixels};

/// The paper's replay capacity (Table 2), in steps.
pub const DEFAULT_CAPACITY: usize = 1_000_000;
// The paper's B = L = 50 (Table 2) are the training loop's defaults,
// written once in `train::defaults()` (stdlib/train.rhai).

/// What every step of this buffer holds; fixed by the first step added.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepSpec {
    /// Pixel observation shape `[C, H, W]`, when the task is seen from pixels.
    pub pixel_shape: Option<[usize; 3]>,
    /// Length of the proprioceptive vector, when one is stored.
    pub proprio_dim: Option<usize>,
    /// Action dimension A.
    pub action_dim: usize,
}

impl StepSpec {
    /// Bytes of one frame (`C*H*W`), 0 without pixels.
    pub fn frame_bytes(&self) -> usize {
        self.pixel_shape.map_or(0, |[c, h, w]| c * h * w)
    }

    /// Bytes one step costs in memory (pixels included only when
    /// `pixels_in_memory`).
    pub fn bytes_per_step(&self, pixels_in_memory: bool) -> usize {
        let floats = self.action_dim + 2 + self.proprio_dim.unwrap_or(0);
        let pixels = if pixels_in_memory {
            self.frame_bytes()
        } else {
            0
        };
        pixels + 4 * floats
    }
}

/// One frame: `C*H*W` uint8 bytes in CHW order and its shape `[C, H, W]`.
#[derive(Debug, Clone, Copy)]
pub struct Pixels<'a> {
    pub data: &'a [u8],
    pub shape: [usize; 3],
}

/// One step to add (see the module docs for the convention).
#[derive(Debug, Clone, Copy)]
pub struct Step<'a> {
    /// Pixels, uint8 in CHW order.
    pub pixels: Option<Pixels<'a>>,
    /// The proprioceptive observation vector.
    pub proprio: Option<&'a [f32]>,
    /// The action that led to this observation (zeros on the first step).
    pub action: &'a [f32],
    /// Reward received on arriving here (0 on the first step).
    pub reward: f32,
    /// Discount received on arriving here (1 on the first step; 0 at a terminal state).
    pub discount: f32,
    /// This step is an episode's reset; it starts a new episode.
    pub first: bool,
    /// This step ends its episode.
    pub last: bool,
}

/// One sampled window: `episode` (its id) from step `start`, `len` steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub episode: u64,
    pub start: usize,
    pub len: usize,
}

/// A batch of `B` windows of `L` steps: the one batch type and layout of
/// drive, from replay through the script API into the world model. It is
/// batch-major, `[B, L, ..]` (as DreamerV3's), and its pixels stay uint8
/// until the world model's own preprocessing maps them to `x/255 - 0.5`.
/// Step `t` of a window holds the observation, the action that led to it
/// and the reward received on arriving there (the module's convention).
#[derive(Debug)]
pub struct Batch {
    /// `[B, L, C, H, W]` uint8 pixels, or `[B, L, D]` f32 state vectors when
    /// the buffer stores no pixels.
    pub obs: tch::Tensor,
    /// `[B, L, D]` f32: the state vectors beside stored pixels (`None`
    /// without pixels, where `obs` holds them, or without state vectors).
    pub proprio: Option<tch::Tensor>,
    /// `[B, L, A]` f32: the action that led to each observation.
    pub action: tch::Tensor,
    /// `[B, L]` f32.
    pub reward: tch::Tensor,
    /// `[B, L]` f32.
    pub discount: tch::Tensor,
    /// `[B, L]` f32: 1 where the step is its episode's reset.
    pub first: tch::Tensor,
}

impl Clone for Batch {
    /// The same tensors (shallow clones), not a copy of the data.
    fn clone(&self) -> Self {
        Batch {
            obs: self.obs.shallow_clone(),
            proprio: self.proprio.as_ref().map(|t| t.shallow_clone()),
            action: self.action.shallow_clone(),
            reward: self.reward.shallow_clone(),
            discount: self.discount.shallow_clone(),
            first: self.first.shallow_clone(),
        }
    }
}

impl Batch {
    /// A batch of observations, actions and rewards alone (tests, benches,
    /// batches built by hand): discount 1 everywhere, and each window taken
    /// to start at its episode's reset.
    pub fn new(obs: tch::Tensor, action: tch::Tensor, reward: tch::Tensor) -> Self {
        let ones = reward.ones_like();
        let first = ones.zeros_like();
        if first.dim() == 2 && first.size()[1] > 0 {
            let _ = first.select(1, 0).fill_(1.0);
        }
        Batch {
            obs,
            proprio: None,
            action,
            reward,
            discount: ones,
            first,
        }
    }

    /// `[B, L]`, the batch and window sizes.
    pub fn batch_and_length(&self) -> (i64, i64) {
        let size = self.obs.size();
        (size[0], size.get(1).copied().unwrap_or(0))
    }
}

/// One stored episode. Steps are appended until it is closed.
#[derive(Debug)]
struct Episode {
    id: u64,
    len: usize,
    closed: bool,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    discounts: Vec<f32>,
    proprio: Vec<f32>,
    pixels: EpisodePixels,
}

/// The FIFO replay buffer. See the module docs.
#[derive(Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    spec: Option<StepSpec>,
    episodes: VecDeque<Episode>,
    stored_steps: usize,
    steps_added: u64,
    next_episode_id: u64,
    rng: SplitMix64,
    disk: Option<DiskStore>,
}

impl ReplayBuffer {
    /// An in-memory buffer holding at most `capacity` steps (whole oldest
    /// episodes are evicted beyond it), sampling with its own RNG seeded by `seed`.
    pub fn new(capacity: usize, seed: u64) -> Result<Self> {
        ensure!(capacity > 0, "replay capacity must be positive, got 0");
        Ok(Self {
            capacity,
            spec: None,
            episodes: VecDeque::new(),
            stored_steps: 0,
            steps_added: 0,
            next_episode_id: 0,
            rng: SplitMix64::new(seed),
            disk: None,
        })
    }

    /// Like [`ReplayBuffer::new`], but pixels go to one file per episode under
    /// `dir` and are read back with positioned reads. `dir` must be new, empty
    /// or a store made before (it holds the store marker): stale episode files
    /// there are removed when the first episode is written.
    pub fn with_disk(capacity: usize, seed: u64, dir: impl AsRef<Path>) -> Result<Self> {
        let mut rb = Self::new(capacity, seed)?;
        rb.disk = Some(DiskStore::open(dir.as_ref())?);
        Ok(rb)
    }

    /// Steps currently stored.
    pub fn len(&self) -> usize {
        self.stored_steps
    }

    /// True when no step is stored.
    pub fn is_empty(&self) -> bool {
        self.stored_steps == 0
    }

    /// Episodes currently stored, the one being written included.
    pub fn num_episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Capacity in steps.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Steps ever added (evicted ones included).
    pub fn steps_added(&self) -> u64 {
        self.steps_added
    }

    /// The step layout, once a step has been added.
    pub fn spec(&self) -> Option<&StepSpec> {
        self.spec.as_ref()
    }

    /// Where pixels are stored on disk, if they are.
    pub fn disk_dir(&self) -> Option<&Path> {
        self.disk.as_ref().map(|d| d.dir())
    }

    /// The sampling RNG's state (it is also saved with the buffer).
    pub fn rng_state(&self) -> u64 {
        self.rng.state()
    }

    /// Restores the sampling RNG's state.
    pub fn set_rng_state(&mut self, state: u64) {
        self.rng.set_state(state);
    }

    /// Lengths of the stored episodes, oldest first.
    pub fn episode_lengths(&self) -> Vec<usize> {
        self.episodes.iter().map(|e| e.len).collect()
    }

    /// Bytes held in memory by the stored steps (vector lengths, not
    /// allocator slack).
    pub fn memory_bytes(&self) -> usize {
        self.episodes
            .iter()
            .map(|e| {
                4 * (e.actions.len() + e.rewards.len() + e.discounts.len() + e.proprio.len())
                    + e.pixels.memory_bytes()
            })
            .sum()
    }

    /// Adds one step. A step with `first` starts a new episode (closing an
    /// unfinished one); a step with `last` closes its episode. The first step
    /// fixes the layout ([`StepSpec`]); later ones must match it.
    pub fn add(&mut self, step: Step<'_>) -> Result<()> {
        let spec = StepSpec {
            pixel_shape: step.pixels.map(|p| p.shape),
            proprio_dim: step.proprio.map(<[f32]>::len),
            action_dim: step.action.len(),
        };
        if self.spec.is_none() {
            ensure!(
                spec.pixel_shape.is_some() || spec.proprio_dim.is_some(),
                "replay step has neither pixels nor a proprio vector"
            );
            ensure!(spec.action_dim > 0, "replay step has an empty action");
            self.spec = Some(spec.clone());
        }
        let known = self.spec.as_ref().expect("set above");
        check_step(known, &spec, &step)?;
        self.push(step)
    }

    fn push(&mut self, step: Step<'_>) -> Result<()> {
        let open = self.episodes.back().is_some_and(|e| !e.closed);
        if step.first {
            if open {
                self.close_current()?;
            }
            let id = self.next_episode_id;
            self.next_episode_id += 1;
            let pixels = match (&mut self.disk, step.pixels) {
                (Some(disk), Some(_)) => disk.create_episode(id)?,
                (None, Some(_)) => EpisodePixels::Memory(Vec::new()),
                (_, None) => EpisodePixels::None,
            };
            self.episodes.push_back(Episode {
                id,
                len: 0,
                closed: false,
                actions: Vec::new(),
                rewards: Vec::new(),
                discounts: Vec::new(),
                proprio: Vec::new(),
                pixels,
            });
        } else if !open {
            bail!("replay step is not marked first but no episode is open (add the reset step with first = true)");
        }
        let ep = self.episodes.back_mut().expect("an open episode");
        if let Some(px) = step.pixels {
            ep.pixels.append(px.data)?;
        }
        ep.actions.extend_from_slice(step.action);
        ep.rewards.push(step.reward);
        ep.discounts.push(step.discount);
        if let Some(p) = step.proprio {
            ep.proprio.extend_from_slice(p);
        }
        ep.len += 1;
        self.stored_steps += 1;
        self.steps_added += 1;
        if step.last {
            self.close_current()?;
        }
        self.evict();
        Ok(())
    }

    /// Closes the episode being written, if any.
    pub fn close_current(&mut self) -> Result<()> {
        if let Some(ep) = self.episodes.back_mut().filter(|e| !e.closed) {
            ep.closed = true;
            ep.pixels.close()?;
            ep.actions.shrink_to_fit();
            ep.rewards.shrink_to_fit();
            ep.discounts.shrink_to_fit();
            ep.proprio.shrink_to_fit();
        }
        Ok(())
    }

    /// FIFO: drops whole oldest episodes while over capacity, never the newest.
    fn evict(&mut self) {
        while self.stored_steps > self.capacity && self.episodes.len() > 1 {
            let old = self.episodes.pop_front().expect("more than one episode");
            self.stored_steps -= old.len;
            old.pixels.remove();
        }
    }

    /// The elements of the largest tensor of a `batch x length` batch (the
    /// pixels, or the widest vector), with checked arithmetic: an error when
    /// that count overflows.
    pub fn batch_elements(&self, batch: usize, length: usize) -> Result<u64> {
        let widest = self.spec.as_ref().map_or(1, |s| {
            s.frame_bytes()
                .max(s.action_dim)
                .max(s.proprio_dim.unwrap_or(0))
                .max(1)
        });
        [batch, length, widest]
            .into_iter()
            .try_fold(1u64, |acc, n| acc.checked_mul(n as u64))
            .with_context(|| {
                format!(
                    "a batch of B={batch} by L={length} steps has more elements than 64 bits count"
                )
            })
    }

    /// Draws `batch` windows of `length` steps, uniformly over every window
    /// that lies inside one episode.
    pub fn sample_windows(&mut self, batch: usize, length: usize) -> Result<Vec<Window>> {
        ensure!(
            batch > 0 && length > 0,
            "sample needs B > 0 and L > 0, got B={batch}, L={length}"
        );
        self.batch_elements(batch, length)?;
        // Cumulative count of valid window starts per episode.
        let mut cumulative = Vec::with_capacity(self.episodes.len());
        let mut total = 0u64;
        for ep in &self.episodes {
            total += (ep.len + 1).saturating_sub(length) as u64;
            cumulative.push(total);
        }
        if total == 0 {
            let longest = self.episodes.iter().map(|e| e.len).max().unwrap_or(0);
            bail!(
                "replay cannot sample windows of L={length}: it holds {} steps in {} episodes, the longest has {longest}",
                self.stored_steps,
                self.episodes.len()
            );
        }
        let mut windows = Vec::with_capacity(batch);
        for _ in 0..batch {
            let k = self.rng.below(total);
            let i = cumulative.partition_point(|&c| c <= k);
            let before = if i == 0 { 0 } else { cumulative[i - 1] };
            windows.push(Window {
                episode: self.episodes[i].id,
                start: (k - before) as usize,
                len: length,
            });
        }
        Ok(windows)
    }

    /// Samples a `B x L` batch (see [`ReplayBuffer::sample_windows`]).
    pub fn sample(&mut self, batch: usize, length: usize) -> Result<Batch> {
        let windows = self.sample_windows(batch, length)?;
        self.gather(&windows)
    }

    /// [`ReplayBuffer::sample`] drawn with a generator of its own, seeded by
    /// `seed`, leaving the buffer's sampling RNG where it was: diagnostics
    /// (the open-loop video at each eval) read the replay without changing
    /// which batches training draws.
    pub fn sample_seeded(&mut self, batch: usize, length: usize, seed: u64) -> Result<Batch> {
        let saved = self.rng.state();
        self.rng = SplitMix64::new(seed);
        let out = self.sample(batch, length);
        self.rng.set_state(saved);
        out
    }

    fn episode_by_id(&self, id: u64) -> Result<&Episode> {
        let first = self.episodes.front().map_or(0, |e| e.id);
        let idx = id.checked_sub(first).map(|i| i as usize);
        idx.and_then(|i| self.episodes.get(i))
            .filter(|e| e.id == id)
            .with_context(|| format!("replay episode {id} is no longer stored"))
    }

    /// Builds the batch-major batch of the given windows (all of one length):
    /// window `j` is row `j`, each copied in one piece.
    pub fn gather(&self, windows: &[Window]) -> Result<Batch> {
        let spec = self.spec.as_ref().context("replay is empty")?;
        let b = windows.len();
        let l = windows.first().map_or(0, |w| w.len);
        ensure!(
            b > 0 && windows.iter().all(|w| w.len == l),
            "gather needs windows of one length"
        );
        self.batch_elements(b, l)?;
        let a = spec.action_dim;
        let frame = spec.frame_bytes();
        let d = spec.proprio_dim.unwrap_or(0);
        let mut pixels = Vec::with_capacity(if spec.pixel_shape.is_some() {
            b * l * frame
        } else {
            0
        });
        let mut proprio = Vec::with_capacity(b * l * d);
        let mut action = Vec::with_capacity(b * l * a);
        let mut reward = Vec::with_capacity(b * l);
        let mut discount = Vec::with_capacity(b * l);
        let mut first = Vec::with_capacity(b * l);
        let mut scratch = Vec::new();
        for w in windows {
            let ep = self.episode_by_id(w.episode)?;
            ensure!(
                w.start + l <= ep.len,
                "window {}..{} lies outside episode {} of {} steps",
                w.start,
                w.start + l,
                w.episode,
                ep.len
            );
            let (s, e) = (w.start, w.start + l);
            if frame > 0 {
                pixels.extend_from_slice(ep.pixels.read(s * frame, l * frame, &mut scratch)?);
            }
            action.extend_from_slice(&ep.actions[s * a..e * a]);
            proprio.extend_from_slice(&ep.proprio[s * d..e * d]);
            reward.extend_from_slice(&ep.rewards[s..e]);
            discount.extend_from_slice(&ep.discounts[s..e]);
            first.extend((s..e).map(|t| if t == 0 { 1.0f32 } else { 0.0 }));
        }
        let (bi, li) = (b as i64, l as i64);
        let proprio = spec
            .proprio_dim
            .map(|d| tch::Tensor::from_slice(&proprio).view([bi, li, d as i64]));
        let (obs, proprio) = match (spec.pixel_shape, proprio) {
            (Some([c, h, w]), proprio) => (
                tch::Tensor::from_slice(&pixels).view([bi, li, c as i64, h as i64, w as i64]),
                proprio,
            ),
            (None, Some(states)) => (states, None),
            (None, None) => bail!("replay stores neither pixels nor state vectors"),
        };
        Ok(Batch {
            obs,
            proprio,
            action: tch::Tensor::from_slice(&action).view([bi, li, a as i64]),
            reward: tch::Tensor::from_slice(&reward).view([bi, li]),
            discount: tch::Tensor::from_slice(&discount).view([bi, li]),
            first: tch::Tensor::from_slice(&first).view([bi, li]),
        })
    }
}

fn check_step(known: &StepSpec, got: &StepSpec, step: &Step<'_>) -> Result<()> {
    ensure!(
        got.action_dim == known.action_dim,
        "replay step action has {} values, the buffer stores {}",
        got.action_dim,
        known.action_dim
    );
    ensure!(
        got.pixel_shape == known.pixel_shape,
        "replay step pixels have shape {:?}, the buffer stores {:?}",
        got.pixel_shape,
        known.pixel_shape
    );
    if let Some(px) = step.pixels {
        ensure!(
            px.data.len() == known.frame_bytes(),
            "replay step has {} pixel bytes, shape {:?} needs {}",
            px.data.len(),
            px.shape,
            known.frame_bytes()
        );
    }
    ensure!(
        got.proprio_dim == known.proprio_dim,
        "replay step proprio has {:?} values, the buffer stores {:?}",
        got.proprio_dim,
        known.proprio_dim
    );
    let finite = step.action.iter().all(|x| x.is_finite())
        && step.reward.is_finite()
        && step.discount.is_finite()
        && step.proprio.is_none_or(|p| p.iter().all(|x| x.is_finite()));
    ensure!(finite, "replay step holds a NaN or infinite value");
    Ok(())
}

/// Converts an HWC RGB frame (as environments render it) to CHW.
pub fn hwc_to_chw(hwc: &[u8], height: usize, width: usize, channels: usize) -> Vec<u8> {
    let mut chw = vec![0u8; hwc.len()];
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                chw[(c * height + y) * width + x] = hwc[(y * width + x) * channels + c];
            }
        }
    }
    chw
}

/// Where the default disk store of a run lives: `<run_dir>/replay`.
pub fn default_disk_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("replay")
}

#[cfg(test)]
mod tests;
