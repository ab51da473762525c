//! Where an episode's pixels live: in memory, or in one file per episode read
//! back with positioned reads (so a million 64x64x3 steps, ~12 GiB, need not
//! fit in RAM).

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// File name of episode `id`'s pixels in a disk store.
pub(crate) fn episode_file_name(id: u64) -> String {
    format!("ep-{id:010}.u8")
}

fn is_episode_file(name: &str) -> bool {
    name.starts_with("ep-") && name.ends_with(".u8")
}

/// A folder of episode pixel files.
#[derive(Debug)]
pub(crate) struct DiskStore {
    dir: PathBuf,
}

impl DiskStore {
    /// Opens (creating) `dir` and removes episode files a previous run left
    /// there: the buffer's contents come from this run or from a checkpoint.
    pub(crate) fn open(dir: &Path) -> Result<Self> {
        fs::create_dir_all(dir)
            .with_context(|| format!("creating replay disk store {}", dir.display()))?;
        let store = Self {
            dir: dir.to_path_buf(),
        };
        store.clear()?;
        Ok(store)
    }

    pub(crate) fn dir(&self) -> &Path {
        &self.dir
    }

    /// Removes every episode file in the store folder.
    pub(crate) fn clear(&self) -> Result<()> {
        let entries =
            fs::read_dir(&self.dir).with_context(|| format!("reading {}", self.dir.display()))?;
        for entry in entries {
            let entry = entry?;
            if entry.file_name().to_str().is_some_and(is_episode_file) {
                fs::remove_file(entry.path())
                    .with_context(|| format!("removing stale {}", entry.path().display()))?;
            }
        }
        Ok(())
    }

    pub(crate) fn episode_path(&self, id: u64) -> PathBuf {
        self.dir.join(episode_file_name(id))
    }

    /// A new, empty episode file open for appending.
    pub(crate) fn create_episode(&self, id: u64) -> Result<EpisodePixels> {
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
