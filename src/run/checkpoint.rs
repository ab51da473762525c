//! Checkpoints: numbered folders `ckpt-<n>` under a run's `checkpoints/`,
//! each with a `MANIFEST.json` of every file's size and CRC-32.
//!
//! Writing is atomic: parts go into `.tmp-ckpt-<n>`, every file and folder is
//! fsynced, the manifest is written last, and one rename publishes the
//! folder. Older checkpoints are pruned only after that, so the previous one
//! always survives a crash mid-write. Numbers only grow, so no checkpoint, a
//! corrupted one included, is ever written over.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::durable::{
    self, checksum_file, copy_synced, sync_dir, Checksum, Publish, SavedFile, Versioned,
};
use crate::replay::ReplayBuffer;

const MANIFEST: &str = "MANIFEST.json";
/// The folder a replay buffer is saved under inside a checkpoint.
pub const REPLAY_PART: &str = "replay";

/// What a checkpoint holds, written last.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// The checkpoint's number (`ckpt-<sequence>`).
    pub sequence: u64,
    /// Caller's description: counters, the settings it must match, ...
    pub meta: Value,
    /// Every file but the manifest, with its size and CRC-32.
    pub files: Vec<SavedFile>,
}

impl Versioned for Manifest {
    const FORMAT: u32 = 1;
    const WHAT: &'static str = "checkpoint manifest";
}

/// The checkpoints folder of a run.
#[derive(Debug, Clone)]
pub struct Checkpoints {
    dir: PathBuf,
    keep: usize,
}

/// A checkpoint that was found but not used, and why.
#[derive(Debug, Clone)]
pub struct Refusal {
    pub path: PathBuf,
    pub reason: String,
}

fn sequence_of(name: &str) -> Option<u64> {
    name.strip_prefix("ckpt-").and_then(|n| n.parse().ok())
}

/// Checks a part name: a relative path of plain components.
fn check_name(name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name != MANIFEST
        && name
            .split('/')
            .all(|c| !c.is_empty() && c != "." && c != ".." && !c.contains('\\'));
    ensure!(
        ok,
        "checkpoint part name {name:?} must be a relative path without '..' (and not {MANIFEST})"
    );
    Ok(())
}

impl Checkpoints {
    /// The checkpoints under `dir` (created if missing), keeping the newest
    /// `keep` (at least 2: the new one and the previous).
    pub fn new(dir: impl Into<PathBuf>, keep: usize) -> Result<Self> {
        let dir = dir.into();
        fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self {
            dir,
            keep: keep.max(2),
        })
    }

    /// The folder holding the checkpoints.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Published checkpoints, oldest first, as `(sequence, path)`.
    pub fn list(&self) -> Result<Vec<(u64, PathBuf)>> {
        let mut found = Vec::new();
        for entry in
            fs::read_dir(&self.dir).with_context(|| format!("reading {}", self.dir.display()))?
        {
            let entry = entry?;
            if let Some(seq) = entry.file_name().to_str().and_then(sequence_of) {
                if entry.path().is_dir() {
                    found.push((seq, entry.path()));
                }
            }
        }
        found.sort();
        Ok(found)
    }

    /// Starts checkpoint number `max existing + 1`, described by `meta`.
    pub fn begin(&self, meta: Value) -> Result<CheckpointWriter> {
        let mut next = 0;
        for entry in fs::read_dir(&self.dir)? {
            let name = entry?.file_name().to_string_lossy().into_owned();
            let seq =
                sequence_of(&name).or_else(|| name.strip_prefix(".tmp-").and_then(sequence_of));
            if let Some(seq) = seq {
                next = next.max(seq + 1);
            }
        }
        // Leftovers of writes that never finished (a crash mid-checkpoint).
        for entry in fs::read_dir(&self.dir)? {
            let entry = entry?;
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(".tmp-ckpt-")
            {
                fs::remove_dir_all(entry.path())
                    .with_context(|| format!("removing unfinished {}", entry.path().display()))?;
            }
        }
        let tmp = self.dir.join(format!(".tmp-ckpt-{next:06}"));
        fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        Ok(CheckpointWriter {
            checkpoints: self.clone(),
            sequence: next,
            tmp,
            files: BTreeMap::new(),
            meta,
        })
    }

    /// The newest checkpoint that verifies, with the newer ones refused on
    /// the way (each with its reason). `None` when there is none at all.
    pub fn latest(&self) -> Result<(Option<Checkpoint>, Vec<Refusal>)> {
        self.latest_repairing(&[])
    }

    /// As [`Checkpoints::latest`], repairing damaged replay pixel parts from
    /// intact copies in `repair_from` (see [`Checkpoint::open_repairing`]).
    pub fn latest_repairing(
        &self,
        repair_from: &[PathBuf],
    ) -> Result<(Option<Checkpoint>, Vec<Refusal>)> {
        let mut refused = Vec::new();
        for (_, path) in self.list()?.into_iter().rev() {
            match Checkpoint::open_repairing(&path, repair_from) {
                Ok(ckpt) => return Ok((Some(ckpt), refused)),
                Err(err) => refused.push(Refusal {
                    path,
                    reason: format!("{err:#}"),
                }),
            }
        }
        Ok((None, refused))
    }

    /// Removes published checkpoints beyond the newest `keep`, but only
    /// those whose manifest parses and whose files have the recorded sizes;
    /// anything else is left in place for inspection.
    fn prune(&self) -> Result<()> {
        let all = self.list()?;
        let excess = all.len().saturating_sub(self.keep);
        for (_, path) in all.into_iter().take(excess) {
            match Checkpoint::read_manifest(&path).and_then(|m| Checkpoint::check_sizes(&path, &m))
            {
                Ok(()) => fs::remove_dir_all(&path)
                    .with_context(|| format!("removing old {}", path.display()))?,
                Err(err) => tracing::warn!(
                    "leaving damaged checkpoint {} in place: {err:#}",
                    path.display()
                ),
            }
        }
        Ok(())
    }
}

/// A checkpoint being written. Nothing is visible until [`CheckpointWriter::commit`].
#[derive(Debug)]
pub struct CheckpointWriter {
    checkpoints: Checkpoints,
    sequence: u64,
    tmp: PathBuf,
    files: BTreeMap<String, SavedFile>,
    meta: Value,
}

impl CheckpointWriter {
    /// The number this checkpoint will have.
    pub fn sequence(&self) -> u64 {
        self.sequence
    }

    /// Where a part that writes itself (e.g. the learner's `save(path)`)
    /// should write the file `name`; it is checksummed at commit.
    pub fn path(&self, name: &str) -> Result<PathBuf> {
        check_name(name)?;
        let path = self.tmp.join(name);
        if let Some(parent) = path.parent() {
            fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        Ok(path)
    }

    /// Stores a named blob.
    pub fn put_bytes(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        let path = self.path(name)?;
        ensure!(
            !self.files.contains_key(name),
            "checkpoint part {name:?} was already written"
        );
        let sum = durable::write(&path, bytes, Publish::Part)?;
        self.files
            .insert(name.to_string(), SavedFile::new(name, sum));
        Ok(())
    }

    /// Stores a JSON document (counters, RNG states, ...).
    pub fn put_json(&mut self, name: &str, value: &Value) -> Result<()> {
        self.put_bytes(name, &serde_json::to_vec_pretty(value)?)
    }

    /// Stores the whole replay buffer (with its RNG) under `replay/`.
    pub fn put_replay(&mut self, replay: &ReplayBuffer) -> Result<()> {
        let dir = self.tmp.join(REPLAY_PART);
        ensure!(
            !dir.exists(),
            "this checkpoint already holds a replay buffer"
        );
        // Closed episodes share the newest checkpoint's copies (see `persist`).
        let previous = self
            .checkpoints
            .list()?
            .pop()
            .map(|(_, path)| path.join(REPLAY_PART));
        for mut saved in replay
            .save_sharing(&dir, previous.as_deref())
            .context("saving the replay buffer into the checkpoint")?
        {
            saved.path = format!("{REPLAY_PART}/{}", saved.path);
            self.files.insert(saved.path.clone(), saved);
        }
        Ok(())
    }

    /// Checksums the files parts wrote themselves, writes the manifest, and
    /// publishes the checkpoint with one rename; then prunes old ones.
    pub fn commit(mut self) -> Result<Checkpoint> {
        let mut dirs = vec![self.tmp.clone()];
        let mut stack = vec![self.tmp.clone()];
        while let Some(dir) = stack.pop() {
            for entry in fs::read_dir(&dir)? {
                let entry = entry?;
                let path = entry.path();
                if entry.file_type()?.is_dir() {
                    dirs.push(path.clone());
                    stack.push(path);
                    continue;
                }
                let rel = path
                    .strip_prefix(&self.tmp)
                    .expect("under the checkpoint")
                    .to_string_lossy()
                    .replace('\\', "/");
                if !self.files.contains_key(&rel) {
                    File::open(&path)
                        .and_then(|f| f.sync_all())
                        .with_context(|| format!("syncing {}", path.display()))?;
                    let sum = checksum_file(&path)?;
                    self.files.insert(rel.clone(), SavedFile::new(rel, sum));
                }
            }
        }
        let manifest = Manifest {
            sequence: self.sequence,
            meta: self.meta.clone(),
            files: self.files.values().cloned().collect(),
        };
        durable::write_json(&self.tmp.join(MANIFEST), &manifest, Publish::Part)?;
        for dir in dirs.iter().rev() {
            sync_dir(dir)?;
        }
        let dest = self
            .checkpoints
            .dir
            .join(format!("ckpt-{:06}", self.sequence));
        ensure!(
            !dest.exists(),
            "{} already exists; refusing to overwrite it",
            dest.display()
        );
        fs::rename(&self.tmp, &dest).with_context(|| {
            format!(
                "publishing checkpoint {} as {}",
                self.tmp.display(),
                dest.display()
            )
        })?;
        sync_dir(&self.checkpoints.dir)?;
        self.checkpoints.prune()?;
        Ok(Checkpoint {
            path: dest,
            manifest,
        })
    }
}

/// A published checkpoint whose files all match its manifest.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    path: PathBuf,
    manifest: Manifest,
}

impl Checkpoint {
    fn read_manifest(dir: &Path) -> Result<Manifest> {
        let manifest: Manifest = durable::read_json(&dir.join(MANIFEST))?;
        // A forged manifest must not name files outside its folder: they
        // would be read, and their sizes and CRCs told, before any check.
        for f in &manifest.files {
            check_name(&f.path)
                .with_context(|| format!("checkpoint {}: {MANIFEST}", dir.display()))?;
        }
        Ok(manifest)
    }

    fn check_sizes(dir: &Path, manifest: &Manifest) -> Result<()> {
        for f in &manifest.files {
            let path = dir.join(&f.path);
            let meta = fs::symlink_metadata(&path).with_context(|| {
                format!("checkpoint {}: part {} is missing", dir.display(), f.path)
            })?;
            ensure!(
                meta.is_file(),
                "checkpoint {}: part {} is not a plain file (a link or a folder)",
                dir.display(),
                f.path
            );
            let bytes = meta.len();
            ensure!(
                bytes == f.bytes,
                "checkpoint {}: part {} has {bytes} bytes, the manifest records {}",
                dir.display(),
                f.path,
                f.bytes
            );
        }
        Ok(())
    }

    /// Opens the checkpoint folder `dir`, verifying every file's size and
    /// CRC-32 against the manifest; the error names the first bad part.
    pub fn open(dir: impl AsRef<Path>) -> Result<Checkpoint> {
        Self::open_repairing(dir, &[])
    }

    /// As [`Checkpoint::open`], but a damaged replay pixel part
    /// (`replay/replay-pixels/ep-*.u8`) is rewritten from a file of the same
    /// name in one of `repair_from` (a run's disk store keeps its own copy of
    /// every episode) whose size and CRC-32 match the manifest; each repair
    /// is logged as a warning.
    pub fn open_repairing(dir: impl AsRef<Path>, repair_from: &[PathBuf]) -> Result<Checkpoint> {
        let dir = dir.as_ref();
        let manifest = Self::read_manifest(dir)?;
        if let Err(err) = Self::check_sizes(dir, &manifest) {
            let damaged = Self::damaged_parts(dir, &manifest, false);
            if Self::repair_plan(&damaged, repair_from).is_err() {
                return Err(err);
            }
        }
        let damaged = Self::damaged_parts(dir, &manifest, true);
        match Self::repair_plan(&damaged, repair_from) {
            Ok(plan) => Self::repair(dir, plan)?,
            Err(f) => {
                let crc = checksum_file(&dir.join(&f.path)).map_or(0, |c: Checksum| c.crc32);
                bail!(
                    "checkpoint {}: part {} is corrupted (CRC-32 {crc:08x}, the manifest records {:08x})",
                    dir.display(),
                    f.path,
                    f.crc32
                );
            }
        }
        Ok(Checkpoint {
            path: dir.to_path_buf(),
            manifest,
        })
    }

    /// The parts whose size (and with `crc`, CRC-32) differ from the manifest.
    fn damaged_parts<'m>(dir: &Path, manifest: &'m Manifest, crc: bool) -> Vec<&'m SavedFile> {
        manifest
            .files
            .iter()
            .filter(|f| {
                let path = dir.join(&f.path);
                if crc {
                    checksum_file(&path).map_or(true, |got| got != f.checksum())
                } else {
                    fs::metadata(&path).map_or(true, |m| m.len() != f.bytes)
                }
            })
            .collect()
    }

    /// An intact copy in `sources` for every `damaged` part (a replay pixel
    /// file whose size and CRC-32 match the manifest), or the first part
    /// that has none.
    fn repair_plan<'m>(
        damaged: &[&'m SavedFile],
        sources: &[PathBuf],
    ) -> std::result::Result<Vec<(&'m SavedFile, PathBuf)>, &'m SavedFile> {
        let prefix = format!("{REPLAY_PART}/{}/", crate::replay::persist::PIXELS_DIR);
        damaged
            .iter()
            .map(|&f| {
                let name = f.path.strip_prefix(&prefix).filter(|n| !n.contains('/'));
                let source = name.and_then(|name| {
                    sources
                        .iter()
                        .map(|s| s.join(name))
                        .find(|s| checksum_file(s).is_ok_and(|got| got == f.checksum()))
                });
                source.map(|s| (f, s)).ok_or(f)
            })
            .collect()
    }

    /// Rewrites each planned part from its intact copy, logging a warning.
    fn repair(dir: &Path, plan: Vec<(&SavedFile, PathBuf)>) -> Result<()> {
        for (f, source) in plan {
            let target = dir.join(&f.path);
            let tmp = target.with_extension("repair-tmp");
            copy_synced(&source, &tmp)?;
            // A rename, not a write: the damaged file may be shared (hard
            // links) with older checkpoints, which are repaired on their own.
            fs::rename(&tmp, &target).with_context(|| format!("replacing {}", target.display()))?;
            if let Some(parent) = target.parent() {
                sync_dir(parent)?;
            }
            tracing::warn!(
                "checkpoint {}: part {} was damaged; repaired from {}",
                dir.display(),
                f.path,
                source.display()
            );
        }
        Ok(())
    }

    /// The checkpoint's folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its number.
    pub fn sequence(&self) -> u64 {
        self.manifest.sequence
    }

    /// The `meta` it was written with.
    pub fn meta(&self) -> &Value {
        &self.manifest.meta
    }

    /// The names of its parts.
    pub fn parts(&self) -> Vec<String> {
        self.manifest.files.iter().map(|f| f.path.clone()).collect()
    }

    /// The path of part `name`, which must be in the manifest.
    pub fn file(&self, name: &str) -> Result<PathBuf> {
        ensure!(
            self.manifest.files.iter().any(|f| f.path == name),
            "checkpoint {} has no part {name:?} (it has: {})",
            self.path.display(),
            self.parts().join(", ")
        );
        Ok(self.path.join(name))
    }

    /// Part `name`'s bytes.
    pub fn bytes(&self, name: &str) -> Result<Vec<u8>> {
        let path = self.file(name)?;
        // Opened beneath the checkpoint's folder: no link leads out of it.
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(
            &mut crate::beneath::open_file(&self.path, Path::new(name))?,
            &mut bytes,
        )
        .with_context(|| format!("reading {}", path.display()))?;
        Ok(bytes)
    }

    /// Part `name` parsed as JSON.
    pub fn json(&self, name: &str) -> Result<Value> {
        serde_json::from_slice(&self.bytes(name)?).with_context(|| {
            format!(
                "checkpoint {}: part {name} is not JSON",
                self.path.display()
            )
        })
    }

    /// Whether it holds a replay buffer.
    pub fn has_replay(&self) -> bool {
        self.manifest
            .files
            .iter()
            .any(|f| f.path.starts_with("replay/"))
    }

    /// The replay buffer it holds (pixels into a disk store at `disk_dir`, or
    /// memory). The manifest was verified on open, so pixels are not re-hashed.
    pub fn replay(&self, disk_dir: Option<&Path>) -> Result<ReplayBuffer> {
        ensure!(
            self.has_replay(),
            "checkpoint {} holds no replay buffer",
            self.path.display()
        );
        ReplayBuffer::load(&self.path.join(REPLAY_PART), disk_dir, false).with_context(|| {
            format!(
                "loading the replay buffer of checkpoint {}",
                self.path.display()
            )
        })
    }

    /// Checks that the settings this checkpoint was written with (its JSON
    /// part `part`, e.g. `config.json`) are `settings`, but for the keys a
    /// resumed run may change ([`crate::run::RESUME_MAY_CHANGE`]); the error
    /// names every key that differs (`agent.horizon: 3 -> 5`).
    pub fn check_settings(&self, part: &str, settings: &Value) -> Result<()> {
        let saved = self.json(part)?;
        let differing = crate::run::differing_settings(&saved, settings);
        ensure!(
            differing.is_empty(),
            "checkpoint {} was written with other settings ({})",
            self.path.display(),
            differing.join("; ")
        );
        Ok(())
    }

    /// Checks that the checkpoint's `meta` agrees with `expected` on every
    /// key `expected` has; the error names each key that differs.
    pub fn check_meta(&self, expected: &Value) -> Result<()> {
        let Some(expected) = expected.as_object() else {
            bail!("expected checkpoint meta must be a map");
        };
        let differing: Vec<String> = expected
            .iter()
            .filter(|(k, v)| self.manifest.meta.get(k.as_str()) != Some(v))
            .map(|(k, v)| {
                let found = self
                    .manifest
                    .meta
                    .get(k.as_str())
                    .map_or("nothing".into(), Value::to_string);
                format!("{k}: checkpoint has {found}, this run has {v}")
            })
            .collect();
        ensure!(
            differing.is_empty(),
            "checkpoint {} does not match this run ({})",
            self.path.display(),
            differing.join("; ")
        );
        Ok(())
    }
}
