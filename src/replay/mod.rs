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
//! Pixels stay uint8 in the batches; the world model converts them to float
//! (`x/255 - 0.5`) once per batch.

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
/// The paper's batch size B (Table 2).
pub const DEFAULT_BATCH: usize = 50;
/// The paper's sequence length L (Table 2).
pub const DEFAULT_LENGTH: usize = 50;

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

/// A time-major batch of windows, as tch tensors on the CPU.
#[derive(Debug)]
pub struct Batch {
    /// `[L, B, C, H, W]` uint8.
    pub pixels: Option<tch::Tensor>,
    /// `[L, B, D]` f32.
    pub proprio: Option<tch::Tensor>,
    /// `[L, B, A]` f32: the action that led to each observation.
    pub action: tch::Tensor,
    /// `[L, B]` f32.
    pub reward: tch::Tensor,
    /// `[L, B]` f32.
    pub discount: tch::Tensor,
    /// `[L, B]` f32: 1 where the step is its episode's reset.
    pub first: tch::Tensor,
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
    /// `dir` (created if missing; stale episode files there are removed) and
    /// are read back with positioned reads.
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
            let pixels = match (&self.disk, step.pixels) {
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

    fn episode_by_id(&self, id: u64) -> Result<&Episode> {
        let first = self.episodes.front().map_or(0, |e| e.id);
        let idx = id.checked_sub(first).map(|i| i as usize);
        idx.and_then(|i| self.episodes.get(i))
            .filter(|e| e.id == id)
            .with_context(|| format!("replay episode {id} is no longer stored"))
    }

    /// Builds the time-major batch of the given windows (all of one length).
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
        let mut pixels = vec![
            0u8;
            if spec.pixel_shape.is_some() {
                l * b * frame
            } else {
                0
            }
        ];
        let mut proprio = vec![0f32; l * b * d];
        let mut action = vec![0f32; l * b * a];
        let mut reward = vec![0f32; l * b];
        let mut discount = vec![0f32; l * b];
        let mut first = vec![0f32; l * b];
        let mut scratch = Vec::new();
        for (j, w) in windows.iter().enumerate() {
            let ep = self.episode_by_id(w.episode)?;
            ensure!(
                w.start + l <= ep.len,
                "window {}..{} lies outside episode {} of {} steps",
                w.start,
                w.start + l,
                w.episode,
                ep.len
            );
            if frame > 0 {
                let window_px = ep.pixels.read(w.start * frame, l * frame, &mut scratch)?;
                for t in 0..l {
                    let dst = (t * b + j) * frame;
                    pixels[dst..dst + frame]
                        .copy_from_slice(&window_px[t * frame..(t + 1) * frame]);
                }
            }
            for t in 0..l {
                let s = w.start + t;
                let row = t * b + j;
                action[row * a..(row + 1) * a].copy_from_slice(&ep.actions[s * a..(s + 1) * a]);
                if d > 0 {
                    proprio[row * d..(row + 1) * d]
                        .copy_from_slice(&ep.proprio[s * d..(s + 1) * d]);
                }
                reward[row] = ep.rewards[s];
                discount[row] = ep.discounts[s];
                first[row] = if s == 0 { 1.0 } else { 0.0 };
            }
        }
        let (li, bi) = (l as i64, b as i64);
        let pixels = spec.pixel_shape.map(|[c, h, w]| {
            tch::Tensor::from_slice(&pixels).view([li, bi, c as i64, h as i64, w as i64])
        });
        let proprio = spec
            .proprio_dim
            .map(|d| tch::Tensor::from_slice(&proprio).view([li, bi, d as i64]));
        Ok(Batch {
            pixels,
            proprio,
            action: tch::Tensor::from_slice(&action).view([li, bi, a as i64]),
            reward: tch::Tensor::from_slice(&reward).view([li, bi]),
            discount: tch::Tensor::from_slice(&discount).view([li, bi]),
            first: tch::Tensor::from_slice(&first).view([li, bi]),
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
