//! Saving and loading a whole replay buffer, its RNG state included, into a
//! folder (a checkpoint part, or a standalone save).
//!
//! Layout of the folder:
//! - `replay.json`: capacity, step layout, RNG state, counters, and for every
//!   episode its length and the size and CRC-32 of its pixel file;
//! - `replay-arrays.bin`: every episode's actions, rewards, discounts and
//!   proprio vectors, little-endian f32, oldest episode first;
//! - `replay-pixels/ep-<id>.u8`: each episode's CHW uint8 frames.
//!
//! A save never shares a file with the live disk store: a closed episode is
//! copied (and fsynced) the first time it is saved, and later saves into a
//! checkpoint hard-link the previous checkpoint's copy (`share_from`), which
//! never changes again. So the pixels exist twice, once in the store and
//! once in the checkpoints, each copy checksummed: one flipped byte in
//! either is detected and can be repaired from the other (see
//! `run::checkpoint`). Loading copies the pixels back into the store.

use std::collections::VecDeque;
use std::fs;
use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};

use super::store::{episode_file_name, DiskEpisode, DiskStore, EpisodePixels};
use super::{Episode, ReplayBuffer, SplitMix64, StepSpec};
use crate::durable::{
    self, checksum_file, copy_synced, sync_dir, Checksum, Publish, SavedFile, Versioned,
};

const META: &str = "replay.json";
const ARRAYS: &str = "replay-arrays.bin";
/// The folder of a save that holds the episodes' pixel files.
pub const PIXELS_DIR: &str = "replay-pixels";

#[derive(Debug, Serialize, Deserialize)]
struct EpisodeMeta {
    id: u64,
    len: usize,
    closed: bool,
    /// Pixel file (relative path), size and CRC-32, when the task has pixels.
    pixels: Option<SavedFile>,
}

#[derive(Debug, Serialize, Deserialize)]
struct ReplayMeta {
    capacity: usize,
    spec: Option<StepSpec>,
    rng_state: u64,
    steps_added: u64,
    next_episode_id: u64,
    arrays: SavedFile,
    episodes: Vec<EpisodeMeta>,
}

impl Versioned for ReplayMeta {
    const FORMAT: u32 = 1;
    const WHAT: &'static str = "replay save";
}

/// Writes a new file of the save and returns its record.
fn write_part(dir: &Path, rel: &str, bytes: &[u8]) -> Result<SavedFile> {
    let sum = durable::write(&dir.join(rel), bytes, Publish::Part)?;
    Ok(SavedFile::new(rel, sum))
}

fn f32s_to_bytes(out: &mut Vec<u8>, xs: &[f32]) {
    for x in xs {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

impl ReplayBuffer {
    /// Saves the whole buffer into the folder `dir` (created; it must not
    /// already hold a save). Returns every file written, `replay.json` last.
    pub fn save(&self, dir: &Path) -> Result<Vec<SavedFile>> {
        self.save_sharing(dir, None)
    }

    /// As [`ReplayBuffer::save`]; a closed disk episode whose pixel file a
    /// previous save `share_from` holds (same size) is hard-linked from
    /// there instead of copied from the store.
    pub fn save_sharing(&self, dir: &Path, share_from: Option<&Path>) -> Result<Vec<SavedFile>> {
        ensure!(
            !dir.join(META).exists(),
            "{} already holds a replay save; refusing to overwrite it",
            dir.display()
        );
        let pixels_dir = dir.join(PIXELS_DIR);
        fs::create_dir_all(&pixels_dir)
            .with_context(|| format!("creating {}", pixels_dir.display()))?;
        let mut files = Vec::new();
        let mut arrays = Vec::new();
        let mut episodes = Vec::with_capacity(self.episodes.len());
        for ep in &self.episodes {
            f32s_to_bytes(&mut arrays, &ep.actions);
            f32s_to_bytes(&mut arrays, &ep.rewards);
            f32s_to_bytes(&mut arrays, &ep.discounts);
            f32s_to_bytes(&mut arrays, &ep.proprio);
            let rel = format!("{PIXELS_DIR}/{}", episode_file_name(ep.id));
            let target = dir.join(&rel);
            let pixels = match &ep.pixels {
                EpisodePixels::None => None,
                EpisodePixels::Memory(bytes) => Some(write_part(dir, &rel, bytes)?),
                EpisodePixels::Disk(d) if !d.is_open() => {
                    // A closed episode never changes: share an earlier save's
                    // copy, else make the save's own (never the store's file).
                    let earlier = share_from.map(|from| from.join(&rel));
                    let shared = earlier.is_some_and(|e| {
                        fs::metadata(&e).is_ok_and(|m| m.len() == d.bytes)
                            && fs::hard_link(&e, &target).is_ok()
                    });
                    if !shared {
                        copy_synced(&d.path, &target)?;
                    }
                    Some(SavedFile {
                        path: rel,
                        bytes: d.bytes,
                        crc32: d.crc32(),
                    })
                }
                EpisodePixels::Disk(d) => {
                    // The open episode keeps growing: copy what it holds now.
                    let mut bytes = Vec::new();
                    ep.pixels.read(0, d.bytes as usize, &mut bytes)?;
                    Some(write_part(dir, &rel, &bytes)?)
                }
            };
            files.extend(pixels.clone());
            episodes.push(EpisodeMeta {
                id: ep.id,
                len: ep.len,
                closed: ep.closed,
                pixels,
            });
        }
        let arrays = write_part(dir, ARRAYS, &arrays)?;
        files.push(arrays.clone());
        let meta = ReplayMeta {
            capacity: self.capacity,
            spec: self.spec.clone(),
            rng_state: self.rng.state(),
            steps_added: self.steps_added,
            next_episode_id: self.next_episode_id,
            arrays,
            episodes,
        };
        let sum = durable::write_json(&dir.join(META), &meta, Publish::Part)?;
        files.push(SavedFile::new(META, sum));
        sync_dir(&pixels_dir)?;
        sync_dir(dir)?;
        Ok(files)
    }

    /// Loads a buffer saved with [`ReplayBuffer::save`]. With `disk_dir` the
    /// pixels go to a disk store there (its stale files are removed first);
    /// otherwise into memory. `verify_pixels` re-checks every pixel file's
    /// CRC-32 (a checkpoint that verified its manifest can skip it).
    pub fn load(dir: &Path, disk_dir: Option<&Path>, verify_pixels: bool) -> Result<ReplayBuffer> {
        let meta_path = dir.join(META);
        let meta: ReplayMeta = durable::read_json(&meta_path)?;
        let arrays_path = dir.join(ARRAYS);
        let arrays =
            fs::read(&arrays_path).with_context(|| format!("reading {}", arrays_path.display()))?;
        check_saved(&arrays_path, &meta.arrays, Checksum::of(&arrays))?;
        let mut rb = match disk_dir {
            Some(d) => ReplayBuffer::with_disk(meta.capacity, 0, d)?,
            None => ReplayBuffer::new(meta.capacity, 0)?,
        };
        rb.spec = meta.spec.clone();
        rb.rng = SplitMix64::new(0);
        rb.rng.set_state(meta.rng_state);
        rb.steps_added = meta.steps_added;
        rb.next_episode_id = meta.next_episode_id;
        let (a, d) = meta
            .spec
            .as_ref()
            .map_or((0, 0), |s| (s.action_dim, s.proprio_dim.unwrap_or(0)));
        // Sizes come from a file: checked arithmetic, never an overflow.
        let frame = match meta.spec.as_ref().and_then(|s| s.pixel_shape) {
            None => 0,
            Some([c, h, w]) => c
                .checked_mul(h)
                .and_then(|ch| ch.checked_mul(w))
                .with_context(|| {
                    format!(
                        "{}: pixel shape [{c}, {h}, {w}] overflows",
                        meta_path.display()
                    )
                })?,
        };
        let sized = |n: usize, per: usize, what: &str, id: u64| {
            n.checked_mul(per).with_context(|| {
                format!(
                    "{}: episode {id} of {n} steps has too many {what}",
                    meta_path.display()
                )
            })
        };
        let mut floats = arrays
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        let mut take = |n: usize, what: &str, id: u64| -> Result<Vec<f32>> {
            let v: Vec<f32> = floats.by_ref().take(n).collect();
            ensure!(
                v.len() == n,
                "{} ends early in episode {id}'s {what}",
                arrays_path.display()
            );
            Ok(v)
        };
        let mut episodes = VecDeque::with_capacity(meta.episodes.len());
        let mut stored_steps = 0usize;
        for em in &meta.episodes {
            stored_steps = stored_steps.checked_add(em.len).with_context(|| {
                format!("{}: the episodes' lengths overflow", meta_path.display())
            })?;
            let actions = take(sized(em.len, a, "actions", em.id)?, "actions", em.id)?;
            let rewards = take(em.len, "rewards", em.id)?;
            let discounts = take(em.len, "discounts", em.id)?;
            let proprio = take(sized(em.len, d, "proprio values", em.id)?, "proprio", em.id)?;
            if let Some(saved) = &em.pixels {
                let rel = format!("{PIXELS_DIR}/{}", episode_file_name(em.id));
                ensure!(
                    saved.path == rel,
                    "{}: episode {}'s pixels are at {:?}, expected {rel:?}",
                    meta_path.display(),
                    em.id,
                    saved.path
                );
                ensure!(
                    Some(saved.bytes)
                        == sized(em.len, frame, "pixel bytes", em.id)
                            .ok()
                            .map(|b| b as u64),
                    "{}: episode {} has {} steps but {} pixel bytes (frames of {frame})",
                    meta_path.display(),
                    em.id,
                    em.len,
                    saved.bytes
                );
            }
            let pixels = match (&em.pixels, &rb.disk) {
                (None, _) => EpisodePixels::None,
                (Some(saved), disk) => load_pixels(dir, saved, disk.as_ref(), em, verify_pixels)?,
            };
            episodes.push_back(Episode {
                id: em.id,
                len: em.len,
                closed: em.closed,
                actions,
                rewards,
                discounts,
                proprio,
                pixels,
            });
        }
        if floats.next().is_some() {
            bail!(
                "{} holds more values than its episodes need",
                arrays_path.display()
            );
        }
        if let Some(store) = rb.disk.as_mut() {
            let keep = episodes.iter().map(|e| e.id).collect();
            store.clear_stale(&keep)?;
        }
        rb.stored_steps = stored_steps;
        rb.episodes = episodes;
        Ok(rb)
    }
}

fn check_saved(path: &Path, saved: &SavedFile, got: Checksum) -> Result<()> {
    ensure!(
        got.bytes == saved.bytes,
        "{} has {} bytes, the replay save records {}",
        path.display(),
        got.bytes,
        saved.bytes
    );
    ensure!(
        got.crc32 == saved.crc32,
        "{} has CRC-32 {:08x}, the replay save records {:08x} (the file is corrupted)",
        path.display(),
        got.crc32,
        saved.crc32
    );
    Ok(())
}

fn load_pixels(
    dir: &Path,
    saved: &SavedFile,
    disk: Option<&DiskStore>,
    em: &EpisodeMeta,
    verify: bool,
) -> Result<EpisodePixels> {
    let src = dir.join(&saved.path);
    match disk {
        None => {
            let bytes = fs::read(&src).with_context(|| format!("reading {}", src.display()))?;
            check_saved(&src, saved, Checksum::of(&bytes))?;
            Ok(EpisodePixels::Memory(bytes))
        }
        Some(store) => {
            if verify {
                check_saved(&src, saved, checksum_file(&src)?)?;
            } else {
                let bytes = fs::metadata(&src)
                    .with_context(|| format!("reading {}", src.display()))?
                    .len();
                ensure!(
                    bytes == saved.bytes,
                    "{} has {bytes} bytes, the replay save records {}",
                    src.display(),
                    saved.bytes
                );
            }
            // The store keeps its own copy, never the save's file (see the
            // module docs). A stale file of that name is unlinked first: it
            // may be a hard link to `src` (saves of older versions), which a
            // copy onto it would truncate.
            let dst = store.episode_path(em.id);
            match fs::remove_file(&dst) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(e).with_context(|| format!("replacing {}", dst.display())),
            }
            fs::copy(&src, &dst)
                .with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
            Ok(EpisodePixels::Disk(DiskEpisode::adopt(
                dst,
                saved.bytes,
                saved.crc32,
                !em.closed,
            )?))
        }
    }
}
