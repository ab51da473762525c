//! Exclusive locks on folders (a run folder, a sweep folder), so two drive
//! processes never write one folder at once.
//!
//! The lock is a `flock` on a small file inside the folder that holds the
//! holder's PID; the kernel drops it when the process ends, however it ends,
//! so a `kill -9` leaves no stale lock behind.

use std::fs::{self, File};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::Path;

use anyhow::{bail, Result};

/// A held lock, released when dropped.
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
}

impl FolderLock {
    /// Takes the lock file `name` in folder `dir`. When another process (or
    /// another handle in this one) holds it, an error names `what` the folder
    /// is and the holder's PID.
    pub fn take(dir: &Path, name: &str, what: &str) -> Result<Self> {
        let path = dir.join(name);
        // Not through a link: the PID would be written wherever it points.
        let mut file = crate::beneath::open_nofollow(
            &path,
            fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false),
        )?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            bail!(
                "{what} {} is in use by another drive process (pid {}); wait for it or stop it first",
                dir.display(),
                holder.trim()
            );
        }
        file.set_len(0)?;
        file.rewind()?;
        write!(file, "{}", std::process::id())?;
        Ok(FolderLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid_until_it_lets_go() {
        let dir = std::env::temp_dir().join(format!("drive-lock-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let first = FolderLock::take(&dir, "x.lock", "run folder").unwrap();
        let err = FolderLock::take(&dir, "x.lock", "run folder")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run folder") && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        drop(first);
        FolderLock::take(&dir, "x.lock", "run folder").unwrap();
        let _ = fs::remove_dir_all(&dir);
    }
}
