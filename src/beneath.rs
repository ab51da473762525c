//! Opening paths beneath a folder, never outside it: the one place where
//! drive turns a path it was given into an open file or folder.
//!
//! Built on `cap-std` (a `Dir` per folder, every open relative to it; on
//! Linux `openat2` with `RESOLVE_BENEATH`): a `..` or a symbolic link that
//! would lead out of the folder, absolute links included, is an error at
//! the moment of the open, so what was checked is what is opened (no race
//! between a check and a later open by name). Code that hands a library a
//! path names the opened descriptor (`/proc/self/fd/N`), which the kernel
//! resolves to that very file or folder.

use std::fs::File;
use std::io::{self, Read};
use std::os::fd::AsRawFd;
use std::path::{Component, Path, PathBuf};

use anyhow::{ensure, Context, Result};
use cap_std::ambient_authority;
pub use cap_std::fs::Dir;

/// Opens the folder `root` itself (a trusted path: the user named it).
pub fn open_root(root: &Path) -> io::Result<Dir> {
    Dir::open_ambient_dir(root, ambient_authority())
}

/// Whether `e` says that a path led out of its folder (a `..` or a link).
pub fn is_escape(e: &io::Error) -> bool {
    e.raw_os_error() == Some(libc::EXDEV)
        || (e.kind() == io::ErrorKind::PermissionDenied && e.to_string().contains("outside"))
}

/// Checks that `rel` is a relative path of plain names: no `..`, `.`, root
/// or empty name (what a manifest may name inside its own folder).
pub fn check_plain(what: &str, rel: &str) -> Result<()> {
    let path = Path::new(rel);
    let plain = !rel.is_empty()
        && !rel.contains('\\')
        && !rel.contains("//")
        && !rel.ends_with('/')
        && path.components().all(|c| matches!(c, Component::Normal(_)))
        && rel
            .split('/')
            .all(|c| !c.is_empty() && c != "." && c != "..");
    ensure!(
        plain,
        "{what} {rel:?} must be a relative path of plain names (no `..`, `.` or leading `/`)"
    );
    Ok(())
}

/// The path that names the open descriptor `fd` (for a library that takes
/// a path): the kernel resolves it to the opened file or folder itself.
pub fn fd_path(fd: &impl AsRawFd) -> PathBuf {
    PathBuf::from(format!("/proc/self/fd/{}", fd.as_raw_fd()))
}

/// Opens `rel` beneath the folder `root` for reading, following links only
/// while they stay beneath it.
pub fn open_file(root: &Path, rel: &Path) -> Result<File> {
    let dir = open_root(root).with_context(|| format!("opening {}", root.display()))?;
    dir.open(rel)
        .map(|f| f.into_std())
        .with_context(|| format!("opening {}", root.join(rel).display()))
}

/// Reads at most `max` bytes of `file`; more is an error naming `what`.
pub fn read_limited(mut file: File, max: u64, what: &Path) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    (&mut file)
        .take(max + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("reading {}", what.display()))?;
    ensure!(
        bytes.len() as u64 <= max,
        "{} is larger than {max} bytes",
        what.display()
    );
    Ok(bytes)
}

/// Creates the folder `rel` (and its parents) beneath `root`, which must
/// exist; a link out of `root` on the way is an error.
pub fn create_dir_all(root: &Path, rel: &Path) -> Result<()> {
    let dir = open_root(root).with_context(|| format!("opening {}", root.display()))?;
    if rel.as_os_str().is_empty() {
        return Ok(());
    }
    dir.create_dir_all(rel)
        .with_context(|| format!("creating {}", root.join(rel).display()))
}

/// Refuses `path` when it is a symbolic link (drive's own files in a run
/// or sweep folder are never written through a link, which could point
/// anywhere); a missing path is fine.
pub fn refuse_link(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) => ensure!(
            !m.file_type().is_symlink(),
            "{} is a symbolic link; drive does not follow links for its own files (remove it)",
            path.display()
        ),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("inspecting {}", path.display())),
    }
    Ok(())
}

/// Opens `path` with `options` without following a link in its last
/// component (`O_NOFOLLOW`): a link there is an error naming it.
pub fn open_nofollow(path: &Path, options: &mut std::fs::OpenOptions) -> Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    options
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                anyhow::anyhow!(
                    "{} is a symbolic link; drive does not follow links for its own files (remove it)",
                    path.display()
                )
            } else {
                anyhow::Error::new(e).context(format!("opening {}", path.display()))
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opens_stay_beneath_their_folder() {
        let dir = std::env::temp_dir().join(format!("drive-beneath-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("root/sub")).unwrap();
        std::fs::write(dir.join("root/sub/f"), "in").unwrap();
        std::fs::write(dir.join("outside"), "out").unwrap();
        std::os::unix::fs::symlink("/etc", dir.join("root/abs")).unwrap();
        std::os::unix::fs::symlink("../outside", dir.join("root/rel")).unwrap();
        std::os::unix::fs::symlink("sub/f", dir.join("root/inside")).unwrap();
        let root = dir.join("root");
        assert!(open_file(&root, Path::new("sub/../sub/f")).is_ok());
        assert!(open_file(&root, Path::new("inside")).is_ok());
        for bad in [
            "abs/passwd",
            "rel",
            "../outside",
            "sub/../../outside",
            "abs/../tmp",
        ] {
            let e = open_file(&root, Path::new(bad)).unwrap_err();
            let io = e.downcast_ref::<io::Error>().unwrap();
            assert!(is_escape(io), "{bad}: {e:#}");
        }
        assert!(check_plain("part", "a/b.json").is_ok());
        for bad in ["", "../x", "/x", "a/../b", "a//b", "./a", "a/"] {
            assert!(check_plain("part", bad).is_err(), "{bad}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
