//! Saving and loading a whole replay buffer, its RNG state included, into a
//! folder (a checkpoint part, or a standalone save).
//!
//! Layout of the folder:
//! - `replay.json`: capacity, step layout, RNG state, counters, and for every
//!   episode its length and the size and CRC-32 of its pixel file;
//! - `replay-arrays.bin`: every episode's actions, rewards, discounts and
//!   proprio vectors, little-endian f32, oldest episode first;
//! - `replay-pixels/ep-<id>.u8`: each episode's CHW uint8 frames. A closed
//!   episode of a disk store is hard-linked, not copied (it never changes
//!   again), so checkpointing a 12 GiB buffer costs no space or time.

use std::collections::VecDeque;
use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};

use super::store::{episode_file_name, DiskEpisode, DiskStore, EpisodePixels};
use super::{Episode, ReplayBuffer, SplitMix64, StepSpec};

const FORMAT: u32 = 1;
const META: &str = "replay.json";
const ARRAYS: &str = "replay-arrays.bin";
const PIXELS_DIR: &str = "replay-pixels";

/// One file written by a save: its path relative to the save folder, its
/// size and CRC-32 (what a checkpoint manifest records).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SavedFile {
    pub path: String,
    pub bytes: u64,
    pub crc32: u32,
}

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
    format: u32,
    capacity: usize,
    spec: Option<StepSpec>,
    rng_state: u64,
    steps_added: u64,
    next_episode_id: u64,
    arrays: SavedFile,
    episodes: Vec<EpisodeMeta>,
}

/// Writes `bytes` to `path`, fsyncs it and returns its size and CRC-32.
pub fn write_synced(path: &Path, rel: &str, bytes: &[u8]) -> Result<SavedFile> {
    let mut file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    file.sync_all()
        .with_context(|| format!("syncing {}", path.display()))?;
    Ok(SavedFile {
        path: rel.to_string(),
        bytes: bytes.len() as u64,
        crc32: crc32fast::hash(bytes),
    })
}

/// Size and CRC-32 of a file, read in 1 MiB chunks.
pub fn checksum_file(path: &Path) -> Result<(u64, u32)> {
    let mut file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = file
            .read(&mut buf)
            .with_context(|| format!("reading {}", path.display()))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        total += n as u64;
    }
    Ok((total, hasher.finalize()))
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
                EpisodePixels::Memory(bytes) => Some(write_synced(&target, &rel, bytes)?),
                EpisodePixels::Disk(d) if !d.is_open() => {
                    // Closed episode files never change: share them.
                    if fs::hard_link(&d.path, &target).is_err() {
                        fs::copy(&d.path, &target).with_context(|| {
                            format!("copying {} to {}", d.path.display(), target.display())
                        })?;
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
                    Some(write_synced(&target, &rel, &bytes)?)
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
        let arrays = write_synced(&dir.join(ARRAYS), ARRAYS, &arrays)?;
        files.push(arrays.clone());
        let meta = ReplayMeta {
            format: FORMAT,
            capacity: self.capacity,
            spec: self.spec.clone(),
            rng_state: self.rng.state(),
            steps_added: self.steps_added,
            next_episode_id: self.next_episode_id,
            arrays,
            episodes,
        };
        let json = serde_json::to_vec_pretty(&meta)?;
        files.push(write_synced(&dir.join(META), META, &json)?);
        File::open(&pixels_dir).and_then(|d| d.sync_all()).ok();
        Ok(files)
    }

    /// Loads a buffer saved with [`ReplayBuffer::save`]. With `disk_dir` the
    /// pixels go to a disk store there (its stale files are removed first);
    /// otherwise into memory. `verify_pixels` re-checks every pixel file's
    /// CRC-32 (a checkpoint that verified its manifest can skip it).
    pub fn load(dir: &Path, disk_dir: Option<&Path>, verify_pixels: bool) -> Result<ReplayBuffer> {
        let meta_path = dir.join(META);
        let meta_bytes = fs::read(&meta_path)
            .with_context(|| format!("reading replay save {}", meta_path.display()))?;
        let meta: ReplayMeta = serde_json::from_slice(&meta_bytes)
            .with_context(|| format!("parsing {}", meta_path.display()))?;
        ensure!(
            meta.format == FORMAT,
            "{} has replay format {}, this drive reads format {FORMAT}",
            meta_path.display(),
            meta.format
        );
        let arrays_path = dir.join(ARRAYS);
        let arrays =
            fs::read(&arrays_path).with_context(|| format!("reading {}", arrays_path.display()))?;
        check_saved(
            &arrays_path,
            &meta.arrays,
            arrays.len() as u64,
            crc32fast::hash(&arrays),
        )?;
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
        for em in &meta.episodes {
            let actions = take(em.len * a, "actions", em.id)?;
            let rewards = take(em.len, "rewards", em.id)?;
            let discounts = take(em.len, "discounts", em.id)?;
            let proprio = take(em.len * d, "proprio", em.id)?;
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
        rb.stored_steps = episodes.iter().map(|e| e.len).sum();
        rb.episodes = episodes;
        Ok(rb)
    }
}

fn check_saved(path: &Path, saved: &SavedFile, bytes: u64, crc: u32) -> Result<()> {
    ensure!(
        bytes == saved.bytes,
        "{} has {bytes} bytes, the replay save records {}",
        path.display(),
        saved.bytes
    );
    ensure!(
        crc == saved.crc32,
        "{} has CRC-32 {crc:08x}, the replay save records {:08x} (the file is corrupted)",
        path.display(),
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
            check_saved(&src, saved, bytes.len() as u64, crc32fast::hash(&bytes))?;
            Ok(EpisodePixels::Memory(bytes))
        }
        Some(store) => {
            if verify {
                let (bytes, crc) = checksum_file(&src)?;
                check_saved(&src, saved, bytes, crc)?;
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
            let dst = store.episode_path(em.id);
            if em.closed {
                if fs::hard_link(&src, &dst).is_err() {
                    fs::copy(&src, &dst).with_context(|| {
                        format!("copying {} to {}", src.display(), dst.display())
                    })?;
                }
            } else {
                // The open episode will be appended to: never share its inode
                // with the save.
                fs::copy(&src, &dst)
                    .with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
            }
            Ok(EpisodePixels::Disk(DiskEpisode::adopt(
                dst,
                saved.bytes,
                saved.crc32,
                !em.closed,
            )?))
        }
    }
}
