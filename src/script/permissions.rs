//! Which files a script may touch: a permission model like Deno's.
//!
//! Under `drive run`, `drive check` and `drive repl` a script
//! - writes only inside its run folder (`--run-dir`, else
//!   `runs/<script>/<utc time>`);
//! - reads only its own folder, the module override folder (`--stdlib`,
//!   `DRIVE_STDLIB`; the embedded stdlib needs no file), its run folder,
//!   and the paths named on the command line (a `--set` value that names an
//!   existing file or folder, e.g. `--set checkpoint=runs/walker/...`).
//!
//! `--allow-read DIR` and `--allow-write DIR` widen this (writing a folder
//! implies reading it), `--allow-all` lifts it. A child of `sweep()` gets
//! at most its parent's permissions ([`Permissions::bounded_by`]).
//!
//! A path is allowed when, with `..` and links resolved as the kernel
//! resolves them, it lies in an allowed folder; it is then opened beneath
//! that folder ([`crate::beneath`]), so a link or `..` that leads out, or
//! one swapped in after the check, is refused at the open. Every refusal
//! names the path, the rule and the flag that would allow it.
//!
//! The policy lives per thread, as the size limits do ([`install`]); a
//! runtime built without one (the library API, tests) is unrestricted.

use crate::beneath::{self, Dir};
use crate::script::args::{err, ApiResult};
use rhai::EvalAltResult;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;

use crate::script::context::RunContext;
use crate::settings::Settings;

/// What the command line allows.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Permissions {
    /// `--allow-all`: no restriction.
    pub all: bool,
    /// `--allow-read` folders or files, and the paths named on the command line.
    pub read: Vec<PathBuf>,
    /// `--allow-write` folders.
    pub write: Vec<PathBuf>,
}

/// The variable through which `sweep()` hands its children the permissions
/// in force in the parent (JSON of [`Permissions`], folders resolved).
pub const PARENT_ENV: &str = "DRIVE_PARENT_PERMISSIONS";

impl Permissions {
    /// No restriction (`--allow-all`).
    pub fn all() -> Self {
        Permissions {
            all: true,
            ..Permissions::default()
        }
    }

    /// These permissions cut down to what `parent` allows: a read root
    /// survives only inside a folder the parent may read, a write root
    /// only inside one it may write. The child's run folder is not in
    /// here; `sweep()` puts it inside the parent's.
    pub fn bounded_by(self, parent: &Permissions) -> Permissions {
        if parent.all {
            return self;
        }
        let readable: Vec<PathBuf> = parent.read.iter().chain(&parent.write).cloned().collect();
        let keep = |roots: Vec<PathBuf>, within: &[PathBuf]| -> Vec<PathBuf> {
            roots
                .into_iter()
                .filter(|r| inside(&resolve(r), within))
                .collect()
        };
        let (read, write) = if self.all {
            (readable.clone(), parent.write.clone())
        } else {
            (keep(self.read, &readable), keep(self.write, &parent.write))
        };
        Permissions {
            all: false,
            read,
            write,
        }
    }
}

/// The policy in force: the permissions and the run whose folder a script
/// may write.
struct Policy {
    permissions: Permissions,
    context: Rc<RunContext>,
}

thread_local! {
    static POLICY: RefCell<Option<Policy>> = const { RefCell::new(None) };
}

/// Puts `permissions` in force for scripts on this thread, with the run
/// folder of `context`; `None` lifts every restriction.
pub fn install(permissions: Option<Permissions>, context: Rc<RunContext>) {
    POLICY.with(|p| {
        *p.borrow_mut() = permissions.map(|permissions| Policy {
            permissions,
            context,
        })
    });
}

/// The permissions in force on this thread, with the run folder added to
/// the write roots (what a child of `sweep()` may get at most); `None`
/// when nothing is restricted.
pub fn in_force() -> Option<Permissions> {
    POLICY.with(|p| {
        let policy = p.borrow();
        let policy = policy.as_ref().filter(|p| !p.permissions.all)?;
        let mut out = policy.permissions.clone();
        out.write.push(policy.context.run_dir_path());
        out.read = out.read.iter().map(|r| resolve(r)).collect();
        out.write = out.write.iter().map(|r| resolve(r)).collect();
        Some(out)
    })
}

fn absolute(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    }
}

/// `path` made absolute and resolved as the kernel would open it: the
/// longest part of it that exists is canonicalised (its links and `..`
/// followed in order, so `link/..` is the link target's parent), and the
/// rest, which holds no link yet, is cleaned of `.` and `..` as text.
pub fn resolve(path: &Path) -> PathBuf {
    let absolute = absolute(path);
    let parts: Vec<Component> = absolute.components().collect();
    for n in (1..=parts.len()).rev() {
        let prefix: PathBuf = parts[..n].iter().collect();
        if let Ok(mut out) = prefix.canonicalize() {
            for c in &parts[n..] {
                match c {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::Normal(name) => out.push(name),
                    _ => {}
                }
            }
            return out;
        }
    }
    absolute
}

fn inside(path: &Path, roots: &[PathBuf]) -> bool {
    roots.iter().any(|root| path.starts_with(resolve(root)))
}

/// Where a refused path's folder is, for the flag that would allow it.
fn folder_of(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.to_path_buf()
    } else {
        path.parent()
            .map_or_else(|| path.to_path_buf(), Path::to_path_buf)
    }
}

/// Read or write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Access {
    Read,
    Write,
}

fn refusal(op: &str, target: &Path, access: Access, run: &Path) -> String {
    match access {
        Access::Write => format!(
            "{op}: writing {} is not allowed: a script writes only inside its run folder {} \
             (allow it with --allow-write {}, or --allow-all)",
            target.display(),
            resolve(run).display(),
            folder_of(target).display()
        ),
        Access::Read => format!(
            "{op}: reading {} is not allowed: a script reads only its own folder, the module \
             folder, its run folder and the paths named on the command line \
             (allow it with --allow-read {}, or --allow-all)",
            target.display(),
            folder_of(target).display()
        ),
    }
}

/// A path a script was allowed, with the allowed folder it lies in opened:
/// every use opens it beneath that folder.
pub struct Granted {
    op: String,
    given: PathBuf,
    /// The allowed folder and the path inside it; `None` when nothing is
    /// restricted (the path is used as given).
    at: Option<(Dir, PathBuf)>,
    refusal: String,
}

fn grant(op: &str, path: &Path, access: Access) -> ApiResult<Granted> {
    POLICY.with(|p| {
        let policy = p.borrow();
        let free = Granted {
            op: op.to_string(),
            given: path.to_path_buf(),
            at: None,
            refusal: String::new(),
        };
        let Some(policy) = policy.as_ref().filter(|p| !p.permissions.all) else {
            return Ok(free);
        };
        let run = policy.context.run_dir_path();
        let mut roots = vec![run.clone()];
        roots.extend(policy.permissions.write.iter().cloned());
        if access == Access::Read {
            roots.extend(policy.permissions.read.iter().cloned());
        }
        let target = resolve(path);
        let why = refusal(op, &target, access, &run);
        for root in &roots {
            let root_path = resolve(root);
            let Ok(rel) = target.strip_prefix(&root_path) else {
                continue;
            };
            if access == Access::Write && root == &run && !root_path.exists() {
                // The run folder is made on first use (a trusted path).
                std::fs::create_dir_all(&root_path).map_err(|e| {
                    err(format!("{op}: cannot create {}: {e}", root_path.display()))
                })?;
            }
            let dir = match beneath::open_root(&root_path) {
                Ok(dir) => dir,
                // A read root may be a file (`--allow-read FILE`).
                Err(_) if root_path.is_file() && rel.as_os_str().is_empty() => {
                    let parent = root_path.parent().unwrap_or(Path::new("/"));
                    let name = root_path.file_name().map(PathBuf::from).unwrap_or_default();
                    match beneath::open_root(parent) {
                        Ok(dir) => {
                            return Ok(Granted {
                                at: Some((dir, name)),
                                refusal: why,
                                ..free
                            })
                        }
                        Err(e) => return Err(err(format!("{op}: {}: {e}", path.display()))),
                    }
                }
                Err(e) => return Err(err(format!("{op}: {}: {e}", path.display()))),
            };
            return Ok(Granted {
                at: Some((dir, rel.to_path_buf())),
                refusal: why,
                ..free
            });
        }
        Err(err(why))
    })
}

/// Allows `op` to read `path` (a file or a folder), or the refusal.
pub fn grant_read(op: &str, path: &Path) -> ApiResult<Granted> {
    grant(op, path, Access::Read)
}

/// Allows `op` to write `path` (a file or a folder it creates), or the refusal.
pub fn grant_write(op: &str, path: &Path) -> ApiResult<Granted> {
    grant(op, path, Access::Write)
}

/// Checks that `op` may write `path` (a file or a folder it creates).
pub fn check_write(op: &str, path: &Path) -> ApiResult<()> {
    grant_write(op, path).map(|_| ())
}

/// Checks that `op` may read `path` (a file or a folder).
pub fn check_read(op: &str, path: &Path) -> ApiResult<()> {
    grant_read(op, path).map(|_| ())
}

/// Why `op` may not read `path`, or `None` when it may.
pub fn read_refusal(op: &str, path: &Path) -> Option<String> {
    grant_read(op, path).err().map(|e| e.to_string())
}

impl Granted {
    /// The path as the script gave it.
    pub fn path(&self) -> &Path {
        &self.given
    }

    /// An error of the open beneath the allowed folder: a link or `..` out
    /// of it is the refusal, anything else names the path.
    fn open_error(&self, e: std::io::Error) -> Box<EvalAltResult> {
        if beneath::is_escape(&e) {
            err(format!(
                "{} (a link or `..` in {} leads out of the allowed folder)",
                self.refusal,
                self.given.display()
            ))
        } else {
            err(format!("{}: {}: {e}", self.op, self.given.display()))
        }
    }

    /// `e` with the descriptor path `io` written as `shown` again.
    fn shown_error(&self, e: anyhow::Error, io: &Path, shown: &Path) -> Box<EvalAltResult> {
        let text = format!("{e:#}");
        // A nested use (read one path, write another) is prefixed once.
        let text = if text.starts_with(&format!("{}: ", self.op)) {
            text
        } else {
            format!("{}: {text}", self.op)
        };
        let (io, shown) = (io.display().to_string(), shown.display().to_string());
        if io.is_empty() {
            return err(text);
        }
        err(text.replace(&io, &shown))
    }

    /// Opens the file (or folder) for reading, beneath its allowed folder.
    pub fn open_read(&self) -> ApiResult<std::fs::File> {
        match &self.at {
            None => std::fs::File::open(&self.given)
                .map_err(|e| err(format!("{}: {}: {e}", self.op, self.given.display()))),
            Some((dir, rel)) => dir
                .open(if rel.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    rel
                })
                .map(|f| f.into_std())
                .map_err(|e| self.open_error(e)),
        }
    }

    /// The file's bytes, at most `max` of them (more is an error).
    pub fn read_limited(&self, max: u64) -> ApiResult<Vec<u8>> {
        let file = self.open_read()?;
        beneath::read_limited(file, max, &self.given)
            .map_err(|e| err(format!("{}: {e:#}", self.op)))
    }

    /// Runs `f` with a path naming the opened file or folder (`f` reads it).
    pub fn with_read<T>(&self, f: impl FnOnce(&Path) -> anyhow::Result<T>) -> ApiResult<T> {
        if self.at.is_none() {
            return f(&self.given).map_err(|e| self.shown_error(e, Path::new(""), Path::new("")));
        }
        let file = self.open_read()?;
        let io = beneath::fd_path(&file);
        f(&io).map_err(|e| self.shown_error(e, &io, &self.given))
    }

    /// Creates the folder (and its parents) beneath its allowed folder and
    /// opens it; `None` when nothing is restricted.
    fn made_dir(&self, rel: &Path) -> ApiResult<Option<Dir>> {
        let Some((dir, _)) = &self.at else {
            return Ok(None);
        };
        if rel.as_os_str().is_empty() {
            return dir.try_clone().map(Some).map_err(|e| self.open_error(e));
        }
        dir.create_dir_all(rel).map_err(|e| self.open_error(e))?;
        dir.open_dir(rel).map(Some).map_err(|e| self.open_error(e))
    }

    /// Creates the folder `path` names (for a handle that keeps using the path).
    pub fn create_dir(&self) -> ApiResult<()> {
        match &self.at {
            None => Ok(()),
            Some((_, rel)) => self.made_dir(&rel.clone()).map(|_| ()),
        }
    }

    /// Runs `f` with a path naming the folder, created and opened beneath
    /// its allowed folder (`f` writes files inside it).
    pub fn with_dir<T>(&self, f: impl FnOnce(&Path) -> anyhow::Result<T>) -> ApiResult<T> {
        let Some((_, rel)) = &self.at else {
            return f(&self.given).map_err(|e| self.shown_error(e, Path::new(""), Path::new("")));
        };
        let dir = self.made_dir(&rel.clone())?.expect("restricted");
        let io = beneath::fd_path(&dir);
        f(&io).map_err(|e| self.shown_error(e, &io, &self.given))
    }

    /// Runs `f` with a path at which to write the file: its folder made and
    /// opened beneath the allowed folder, the file's name inside it. A link
    /// in the file's place is refused (a writer would follow it).
    pub fn with_write<T>(&self, f: impl FnOnce(&Path) -> anyhow::Result<T>) -> ApiResult<T> {
        let Some((_, rel)) = &self.at else {
            return f(&self.given).map_err(|e| self.shown_error(e, Path::new(""), Path::new("")));
        };
        let (Some(name), parent) = (rel.file_name(), rel.parent().unwrap_or(Path::new(""))) else {
            return Err(err(format!(
                "{}: {} is a folder, not a file",
                self.op,
                self.given.display()
            )));
        };
        let dir = self.made_dir(parent)?.expect("restricted");
        if let Ok(m) = dir.symlink_metadata(name) {
            if m.file_type().is_symlink() {
                return Err(err(format!(
                    "{}: {} is a symbolic link; a script does not write through links (remove it)",
                    self.op,
                    self.given.display()
                )));
            }
        }
        let io_dir = beneath::fd_path(&dir);
        let shown_dir = self
            .given
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        f(&io_dir.join(name)).map_err(|e| self.shown_error(e, &io_dir, shown_dir))
    }
}

/// Whether a folder a `--set` value names opens reads to a broad tree: the
/// root, the home folder or the system's temporary folder (or one above).
pub fn is_broad_folder(path: &Path) -> bool {
    if !path.is_dir() {
        return false;
    }
    let p = resolve(path);
    let mut broad = vec![PathBuf::from("/"), resolve(&std::env::temp_dir())];
    broad.extend(std::env::var_os("HOME").map(|h| resolve(Path::new(&h))));
    broad.push(PathBuf::from("/tmp"));
    broad.iter().any(|b| b.starts_with(&p))
}

/// `drive run`'s permissions for `script` (see the module doc): its own
/// folder (the current one without a script), the module folder, every
/// `--set` value that names an existing path, and the `--allow-*` paths.
/// A `--set` value naming a broad folder (the root, home, the temporary
/// folder) opens reads to that whole tree: it is warned about.
pub fn for_script(
    script: Option<&Path>,
    stdlib: Option<PathBuf>,
    settings: &Settings,
    allow_read: &[PathBuf],
    allow_write: &[PathBuf],
) -> Permissions {
    let own = script
        .and_then(|s| s.parent())
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let mut read = vec![own];
    read.extend(stdlib.or_else(|| std::env::var_os("DRIVE_STDLIB").map(PathBuf::from)));
    for (key, value) in settings.iter() {
        let path = PathBuf::from(value.to_string());
        if !value.is_string() || !path.exists() {
            continue;
        }
        if is_broad_folder(&path) {
            tracing::warn!(
                "--set {key}={}: the script may now read everything under {} (a --set value naming a folder allows reading it); name a narrower folder or file",
                path.display(),
                resolve(&path).display()
            );
        }
        read.push(path);
    }
    read.extend(allow_read.iter().cloned());
    Permissions {
        all: false,
        read,
        write: allow_write.to_vec(),
    }
}

/// The permissions a parent `sweep()` handed this process
/// ([`PARENT_ENV`]); `None` when it was not started by one. A variable that
/// does not parse allows nothing beyond the run folder.
pub fn parent_bound() -> Option<Permissions> {
    let text = std::env::var(PARENT_ENV).ok()?;
    Some(serde_json::from_str(&text).unwrap_or_default())
}

/// Checks a file name a script joins to a folder it owns (`plot_path`,
/// `video_path`): one plain relative path, no `..`, not absolute.
pub fn check_name(op: &str, name: &str) -> ApiResult<()> {
    let ok = !name.is_empty()
        && Path::new(name)
            .components()
            .all(|c| matches!(c, Component::Normal(_)));
    if ok {
        Ok(())
    } else {
        Err(err(format!(
            "{op}: {name:?} must be a relative file name without `..`"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::Settings;

    #[test]
    fn resolve_removes_dots_and_links() {
        let dir = std::env::temp_dir().join(format!("drive-perm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("run")).unwrap();
        std::os::unix::fs::symlink("/etc", dir.join("run/escape")).unwrap();
        let dir = dir.canonicalize().unwrap();
        assert_eq!(resolve(&dir.join("run/../run/./x")), dir.join("run/x"));
        assert_eq!(
            resolve(&dir.join("run/escape/passwd")),
            Path::new("/etc/passwd")
        );
        assert_eq!(
            resolve(&dir.join("run/new/deeper")),
            dir.join("run/new/deeper")
        );

        let ctx = Rc::new(RunContext::new(
            Settings::default(),
            0,
            Some(dir.join("run")),
            "t",
        ));
        install(Some(Permissions::default()), ctx.clone());
        assert!(check_write("save", &dir.join("run/a/b.ckpt")).is_ok());
        let e = check_write("save", &dir.join("run/../outside.ckpt")).unwrap_err();
        assert!(e.to_string().contains("--allow-write"), "{e}");
        let e = check_write("save", &dir.join("run/escape/x")).unwrap_err();
        assert!(e.to_string().contains("writing /etc/x"), "{e}");
        // `escape/..` is the link target's parent (`/`), not `run`.
        assert_eq!(
            resolve(&dir.join("run/escape/../tmp/pwn")),
            Path::new("/tmp/pwn")
        );
        let e = check_write("save", &dir.join("run/escape/../tmp/pwn")).unwrap_err();
        assert!(e.to_string().contains("writing /tmp/pwn"), "{e}");
        let e = grant_write("save", &dir.join("run/escape/../pwn"))
            .and_then(|g| g.with_write(|p| Ok(std::fs::write(p, "x")?)))
            .unwrap_err();
        assert!(e.to_string().contains("not allowed"), "{e}");
        assert!(!Path::new("/pwn").exists());
        assert!(check_read("load", &dir.join("run/x")).is_ok());
        let e = check_read("load", Path::new("/etc/passwd")).unwrap_err();
        assert!(e.to_string().contains("--allow-read /etc"), "{e}");
        install(
            Some(Permissions {
                read: vec![PathBuf::from("/etc")],
                ..Permissions::default()
            }),
            ctx.clone(),
        );
        assert!(check_read("load", Path::new("/etc/passwd")).is_ok());
        assert!(check_write("save", Path::new("/etc/x")).is_err());
        install(Some(Permissions::all()), ctx.clone());
        assert!(check_write("save", Path::new("/etc/x")).is_ok());
        install(None, ctx);
        assert!(check_write("save", Path::new("/etc/x")).is_ok());
        assert!(check_name("plot_path", "a/b.png").is_ok());
        assert!(check_name("plot_path", "../../x").is_err());
        assert!(check_name("plot_path", "/abs").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
