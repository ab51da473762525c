//! Where an episode's pixels live: in memory, or in one file per episode read
//! back with positioned reads (so a million 64x64x3 steps, ~12 GiB, need not
//! fit in RAM).

use std::collections::HashSet;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use anyhow::{ensure, Context, Result};

/// The file that marks a folder as a disk store. Only a folder with it (or
/// an empty one, which gets it) is used: a store deletes its stale episode
/// files, so it must never take a folder of someone else's files.
pub(crate) const STORE_MARKER: &str = ".drive-replay-store";

/// File name of episode `id`'s pixels in a disk store.
pub(crate) fn episode_file_name(id: u64) -> String {
    format!("ep-{id:010}.u8")
}

fn episode_id(name: &str) -> Option<u64> {
    name.strip_prefix("ep-")?.strip_suffix(".u8")?.parse().ok()
}

/// A folder of episode pixel files.
#[derive(Debug)]
pub(crate) struct DiskStore {
    dir: PathBuf,
    /// Whether the episode files a previous buffer left here are gone. They
    /// stay until this buffer writes its first episode (or adopts a
    /// checkpoint's), so a resume can still repair a checkpoint from them.
    stale_cleared: bool,
}

impl DiskStore {
    /// Opens (creating) the store folder `dir`: a folder with the store
    /// marker, or an empty one, which gets the marker. Episode files a
    /// previous run left there are removed once this buffer writes its
    /// first episode.
    pub(crate) fn open(dir: &Path) -> Result<Self> {
        fs::create_dir_all(dir)
            .with_context(|| format!("creating replay disk store {}", dir.display()))?;
        let marker = dir.join(STORE_MARKER);
        if !marker.exists() {
            let mut foreign: Vec<String> = fs::read_dir(dir)
                .with_context(|| format!("reading {}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
                .collect();
            foreign.sort();
            ensure!(
                foreign.is_empty(),
                "replay disk folder {} was not made by a replay buffer (it holds {} but no {STORE_MARKER}); \
                 a store deletes stale episode files, so it only takes an empty or new folder, or one it made",
                dir.display(),
                foreign.iter().take(3).cloned().collect::<Vec<_>>().join(", ")
                    + if foreign.len() > 3 { ", ..." } else { "" }
            );
            crate::durable::write(
                &marker,
                b"A drive replay disk store: ep-*.u8 hold episode pixels; stale ones are deleted.\n",
                crate::durable::Publish::Part,
            )?;
            crate::durable::sync_dir(dir)?;
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            stale_cleared: false,
        })
    }

    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes every episode file in the store folder but those of `keep`.
    pub(crate) fn clear_stale(&mut self, keep: &HashSet<u64>) -> Result<()> {
        let entries =
            fs::read_dir(&self.dir).with_context(|| format!("reading {}", self.dir.display()))?;
        for entry in entries {
            let entry = entry?;
            let id = entry.file_name().to_str().and_then(episode_id);
            if id.is_some_and(|id| !keep.contains(&id)) {
                fs::remove_file(entry.path())
                    .with_context(|| format!("removing stale {}", entry.path().display()))?;
            }
        }
        self.stale_cleared = true;
        Ok(())
    }

    pub(crate) fn episode_path(&self, id: u64) -> PathBuf {
        self.dir.join(episode_file_name(id))
    }

    /// A new, empty episode file open for appending (the first one removes
    /// the stale files of a previous buffer).
    pub(crate) fn create_episode(&mut self, id: u64) -> Result<EpisodePixels> {
        if !self.stale_cleared {
            self.clear_stale(&HashSet::new())?;
        }
        let path = self.episode_path(id);
        let file = OpenOptions::new()
            .create(true)
            .truncate(true)
            .write(true)
            .read(true)
            .open(&path)
            .with_context(|| format!("creating replay episode file {}", path.display()))?;
        Ok(EpisodePixels::Disk(DiskEpisode {
            path,
            writer: Some(file),
            bytes: 0,
            crc: crc32fast::Hasher::new(),
        }))
    }
}

/// An episode's pixels on disk. The checksum is kept up to date while
/// appending, so checkpoints never have to re-read closed episodes.
#[derive(Debug)]
pub(crate) struct DiskEpisode {
    pub(crate) path: PathBuf,
    /// Open while the episode is being written.
    writer: Option<File>,
    pub(crate) bytes: u64,
    crc: crc32fast::Hasher,
}

impl DiskEpisode {
    /// Adopts an existing file of `bytes` bytes with CRC-32 `crc`, e.g. one
    /// restored from a checkpoint; `open` keeps it writable for appending.
    pub(crate) fn adopt(path: PathBuf, bytes: u64, crc: u32, open: bool) -> Result<Self> {
        let writer = if open {
            let file = OpenOptions::new()
                .write(true)
                .read(true)
                .open(&path)
                .with_context(|| format!("opening replay episode file {}", path.display()))?;
            // Drop anything written after the checkpoint.
            file.set_len(bytes)?;
            Some(file)
        } else {
            None
        };
        Ok(Self {
            path,
            writer,
            bytes,
            crc: crc32fast::Hasher::new_with_initial_len(crc, bytes),
        })
    }

    /// Open for appending (the episode is still being written).
    pub(crate) fn is_open(&self) -> bool {
        self.writer.is_some()
    }

    pub(crate) fn crc32(&self) -> u32 {
        self.crc.clone().finalize()
    }
}

/// The pixels of one episode.
#[derive(Debug)]
pub(crate) enum EpisodePixels {
    /// The task has no pixel observations.
    None,
    Memory(Vec<u8>),
    Disk(DiskEpisode),
}

impl EpisodePixels {
    pub(crate) fn memory_bytes(&self) -> usize {
        match self {
            EpisodePixels::Memory(v) => v.len(),
            _ => 0,
        }
    }

    pub(crate) fn append(&mut self, frame: &[u8]) -> Result<()> {
        match self {
            EpisodePixels::None => anyhow::bail!("this replay episode stores no pixels"),
            EpisodePixels::Memory(v) => v.extend_from_slice(frame),
            EpisodePixels::Disk(d) => {
                let file = d.writer.as_mut().with_context(|| {
                    format!("replay episode file {} is already closed", d.path.display())
                })?;
                // Positioned write at the end we know, so a file adopted from a
                // checkpoint continues exactly where that left it.
                file.write_all_at(frame, d.bytes)
                    .with_context(|| format!("writing replay pixels to {}", d.path.display()))?;
                d.bytes += frame.len() as u64;
                d.crc.update(frame);
            }
        }
        Ok(())
    }

    /// Ends writing: a disk episode's file is flushed and closed.
    pub(crate) fn close(&mut self) -> Result<()> {
        match self {
            EpisodePixels::Memory(v) => v.shrink_to_fit(),
            EpisodePixels::Disk(d) => {
                if let Some(mut file) = d.writer.take() {
                    file.flush()?;
                }
            }
            EpisodePixels::None => {}
        }
        Ok(())
    }

    /// `len` bytes from byte `offset`; disk episodes read into `scratch`.
    pub(crate) fn read<'a>(
        &'a self,
        offset: usize,
        len: usize,
        scratch: &'a mut Vec<u8>,
    ) -> Result<&'a [u8]> {
        match self {
            EpisodePixels::None => anyhow::bail!("this replay episode stores no pixels"),
            EpisodePixels::Memory(v) => v
                .get(offset..offset + len)
                .context("replay pixel read past the episode's end"),
            EpisodePixels::Disk(d) => {
                scratch.resize(len, 0);
                let buf = scratch.as_mut_slice();
                match &d.writer {
                    Some(file) => file.read_exact_at(buf, offset as u64),
                    None => File::open(&d.path).and_then(|f| f.read_exact_at(buf, offset as u64)),
                }
                .with_context(|| {
                    format!("reading {len} bytes at {offset} from {}", d.path.display())
                })?;
                Ok(scratch.as_slice())
            }
        }
    }

    /// Deletes a disk episode's file (eviction).
    pub(crate) fn remove(self) {
        if let EpisodePixels::Disk(d) = self {
            drop(d.writer);
            if let Err(err) = fs::remove_file(&d.path) {
                tracing::warn!(
                    "could not remove evicted replay file {}: {err}",
                    d.path.display()
                );
            }
        }
    }
}
