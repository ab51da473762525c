//! Files that survive a crash: the one durable write ([`write`]), the
//! folder sync that makes new names durable, checksums, and versioned JSON
//! documents ([`write_json`], [`read_json`]). Replay saves, checkpoints, run
//! folders and sweep manifests all write through here.

use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// A file's size and CRC-32.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checksum {
    pub bytes: u64,
    pub crc32: u32,
}

impl Checksum {
    /// The checksum of `bytes`.
    pub fn of(bytes: &[u8]) -> Self {
        Checksum {
            bytes: bytes.len() as u64,
            crc32: crc32fast::hash(bytes),
        }
    }
}

/// One file of a save: its path relative to the save's folder, its size
/// and CRC-32 (what a replay save and a checkpoint manifest record).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SavedFile {
    pub path: String,
    pub bytes: u64,
    pub crc32: u32,
}

impl SavedFile {
    /// The record of the file at `path` (relative) with `sum`.
    pub fn new(path: impl Into<String>, sum: Checksum) -> Self {
        SavedFile {
            path: path.into(),
            bytes: sum.bytes,
            crc32: sum.crc32,
        }
    }

    /// The size and CRC-32 it records.
    pub fn checksum(&self) -> Checksum {
        Checksum {
            bytes: self.bytes,
            crc32: self.crc32,
        }
    }
}

/// How [`write`] puts a file in place.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publish {
    /// Straight into `path`: a new part of a folder that is published as a
    /// whole afterwards (a checkpoint's rename, a replay save's
    /// `replay.json` written last), whose names the caller then syncs
    /// with [`sync_dir`].
    Part,
    /// Into a temporary file beside `path`, renamed over it, then the
    /// folder synced: a crash leaves the old file or the new one, never a
    /// part, and a reader never sees half of it.
    Replace,
}

/// Writes `bytes` to `path`, fsynced, never through a link (one left in a
/// run folder could point anywhere); returns their size and CRC-32.
pub fn write(path: &Path, bytes: &[u8], publish: Publish) -> Result<Checksum> {
    let target = match publish {
        Publish::Part => path.to_path_buf(),
        Publish::Replace => {
            let name = path
                .file_name()
                .with_context(|| format!("cannot write {}: no file name", path.display()))?;
            path.with_file_name(format!(".{}.tmp", name.to_string_lossy()))
        }
    };
    let mut file = crate::beneath::open_nofollow(
        &target,
        File::options().write(true).create(true).truncate(true),
    )?;
    file.write_all(bytes)
        .with_context(|| format!("writing {}", target.display()))?;
    file.sync_all()
        .with_context(|| format!("syncing {}", target.display()))?;
    if publish == Publish::Replace {
        fs::rename(&target, path)
            .with_context(|| format!("renaming {} to {}", target.display(), path.display()))?;
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        sync_dir(dir)?;
    }
    Ok(Checksum::of(bytes))
}

/// Fsyncs a folder, so the names created or renamed in it are durable.
pub fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing folder {}", dir.display()))
}

/// Copies `from` to `to` and fsyncs the copy.
pub fn copy_synced(from: &Path, to: &Path) -> Result<()> {
    let ctx = || format!("copying {} to {}", from.display(), to.display());
    fs::copy(from, to).with_context(ctx)?;
    File::open(to).and_then(|f| f.sync_all()).with_context(ctx)
}

/// Size and CRC-32 of a file, read in 1 MiB chunks.
pub fn checksum_file(path: &Path) -> Result<Checksum> {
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
    Ok(Checksum {
        bytes: total,
        crc32: hasher.finalize(),
    })
}

/// A JSON document that records the version of its layout in a `format`
/// field, first: [`write_json`] adds it, [`read_json`] checks it before
/// reading anything else, so a file of another version is refused by name
/// rather than misread.
pub trait Versioned: Serialize + DeserializeOwned {
    /// The layout this drive writes and reads.
    const FORMAT: u32;
    /// What the document is, for errors ("replay save").
    const WHAT: &'static str;
}

/// A document with its version in front, as written.
#[derive(Serialize)]
struct Stamped<'a, T> {
    format: u32,
    #[serde(flatten)]
    doc: &'a T,
}

/// Only the version of a document.
#[derive(Deserialize)]
struct Version {
    format: Option<u32>,
}

/// Writes `doc` as pretty JSON with its `format`, durably.
pub fn write_json<T: Versioned>(path: &Path, doc: &T, publish: Publish) -> Result<Checksum> {
    let stamped = Stamped {
        format: T::FORMAT,
        doc,
    };
    let bytes = serde_json::to_vec_pretty(&stamped)
        .with_context(|| format!("writing the {} {}", T::WHAT, path.display()))?;
    write(path, &bytes, publish)
}

/// Reads a document written by [`write_json`]. The error names the file
/// when it is missing, corrupt (not JSON, or not this document) or of
/// another format.
pub fn read_json<T: Versioned>(path: &Path) -> Result<T> {
    let bytes =
        fs::read(path).with_context(|| format!("reading the {} {}", T::WHAT, path.display()))?;
    parse_json(path, &bytes)
}

/// As [`read_json`], `None` when there is no file at `path`.
pub fn read_json_if_present<T: Versioned>(path: &Path) -> Result<Option<T>> {
    match fs::read(path) {
        Ok(bytes) => parse_json(path, &bytes).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading the {} {}", T::WHAT, path.display())),
    }
}

fn parse_json<T: Versioned>(path: &Path, bytes: &[u8]) -> Result<T> {
    let corrupt = || {
        format!(
            "{} does not parse as a {} (corrupted, or not one)",
            path.display(),
            T::WHAT
        )
    };
    let version: Version = serde_json::from_slice(bytes).with_context(corrupt)?;
    match version.format {
        Some(f) if f == T::FORMAT => {}
        Some(f) => bail!(
            "{} has {} format {f}, this drive reads format {}{}",
            path.display(),
            T::WHAT,
            T::FORMAT,
            if f > T::FORMAT {
                " (written by a newer drive)"
            } else {
                ""
            }
        ),
        None => bail!("{}: no format field", corrupt()),
    }
    serde_json::from_slice(bytes).with_context(corrupt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Doc {
        name: String,
        n: u64,
    }

    impl Versioned for Doc {
        const FORMAT: u32 = 2;
        const WHAT: &'static str = "test document";
    }

    fn scratch(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("drive-durable-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_versioned_document_round_trips_with_its_format_first() {
        let dir = scratch("round");
        let path = dir.join("doc.json");
        let doc = Doc {
            name: "a".into(),
            n: u64::MAX,
        };
        let sum = write_json(&path, &doc, Publish::Replace).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        assert!(
            text.starts_with("{\n  \"format\": 2,\n  \"name\""),
            "{text}"
        );
        assert_eq!(sum, Checksum::of(text.as_bytes()));
        assert_eq!(checksum_file(&path).unwrap(), sum);
        assert_eq!(read_json::<Doc>(&path).unwrap(), doc);
        assert!(!dir.join(".doc.json.tmp").exists());
        assert!(read_json_if_present::<Doc>(&dir.join("none"))
            .unwrap()
            .is_none());
        let err = format!("{:#}", read_json::<Doc>(&dir.join("none")).unwrap_err());
        assert!(err.contains("reading the test document"), "{err}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn another_format_or_a_corrupt_file_is_refused_by_name() {
        let dir = scratch("refuse");
        let path = dir.join("doc.json");
        let refuse = |text: &str| {
            fs::write(&path, text).unwrap();
            format!("{:#}", read_json::<Doc>(&path).unwrap_err())
        };
        // A newer layout is named as such, before its fields are read.
        let err = refuse(r#"{"format": 3, "renamed": true}"#);
        assert!(
            err.contains(
                "has test document format 3, this drive reads format 2 (written by a newer drive)"
            ),
            "{err}"
        );
        let err = refuse(r#"{"format": 1, "name": "a", "n": 1}"#);
        assert!(err.ends_with("this drive reads format 2"), "{err}");
        for text in [
            r#"{ "format": 2,"#,
            r#"{"format": 2, "name": 1}"#,
            r#""text""#,
        ] {
            let err = refuse(text);
            assert!(
                err.contains("doc.json does not parse as a test document"),
                "{err}"
            );
        }
        let err = refuse(r#"{"name": "a", "n": 1}"#);
        assert!(err.ends_with("no format field"), "{err}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_write_never_follows_a_link() {
        let dir = scratch("link");
        let outside = dir.join("outside");
        fs::write(&outside, b"keep").unwrap();
        std::os::unix::fs::symlink(&outside, dir.join("part")).unwrap();
        assert!(write(&dir.join("part"), b"x", Publish::Part).is_err());
        assert_eq!(fs::read(&outside).unwrap(), b"keep");
        let _ = fs::remove_dir_all(&dir);
    }
}
