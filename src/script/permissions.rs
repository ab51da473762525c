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
//! implies reading it), `--allow-all` lifts it. Paths are compared after
//! `..` and symbolic links are resolved, so neither leads out of a folder.
//! Every refusal names the path, the rule and the flag that would allow it.
//!
//! The policy lives per thread, as the size limits do ([`install`]); a
//! runtime built without one (the library API, tests) is unrestricted.

use crate::script::args::ApiResult;
use rhai::EvalAltResult;
use std::cell::RefCell;
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;

use crate::script::context::RunContext;

/// What the command line allows.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Permissions {
    /// `--allow-all`: no restriction.
    pub all: bool,
    /// `--allow-read` folders or files, and the paths named on the command line.
    pub read: Vec<PathBuf>,
    /// `--allow-write` folders.
    pub write: Vec<PathBuf>,
}

impl Permissions {
    /// No restriction (`--allow-all`).
    pub fn all() -> Self {
        Permissions {
            all: true,
            ..Permissions::default()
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

/// `path` made absolute, `.` and `..` resolved, and symbolic links resolved
/// in the longest part of it that exists (so a link cannot lead out).
pub fn resolve(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    let mut lexical = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::ParentDir => {
                lexical.pop();
            }
            Component::CurDir => {}
            other => lexical.push(other),
        }
    }
    // Canonicalise the deepest existing ancestor, keep the rest as written.
    let mut existing = lexical.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match existing.file_name() {
            Some(name) => {
                rest.push(name.to_os_string());
                existing.pop();
            }
            None => break,
        }
    }
    let mut out = existing.canonicalize().unwrap_or(existing);
    out.extend(rest.iter().rev());
    out
}

fn inside(path: &Path, roots: &[PathBuf]) -> bool {
    roots.iter().any(|root| path.starts_with(resolve(root)))
}

fn error(msg: String) -> Box<EvalAltResult> {
    msg.into()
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

/// Checks that `op` may write `path` (a file or a folder it creates).
pub fn check_write(op: &str, path: &Path) -> ApiResult<()> {
    POLICY.with(|p| {
        let policy = p.borrow();
        let Some(policy) = policy.as_ref().filter(|p| !p.permissions.all) else {
            return Ok(());
        };
        let target = resolve(path);
        let run = policy.context.run_dir_path();
        let mut roots = vec![run.clone()];
        roots.extend(policy.permissions.write.iter().cloned());
        if inside(&target, &roots) {
            return Ok(());
        }
        Err(error(format!(
            "{op}: writing {} is not allowed: a script writes only inside its run folder {} \
             (allow it with --allow-write {}, or --allow-all)",
            target.display(),
            resolve(&run).display(),
            folder_of(&target).display()
        )))
    })
}

/// Checks that `op` may read `path` (a file or a folder).
pub fn check_read(op: &str, path: &Path) -> ApiResult<()> {
    read_refusal(op, path).map_or(Ok(()), |msg| Err(error(msg)))
}

/// Why `op` may not read `path`, or `None` when it may.
pub fn read_refusal(op: &str, path: &Path) -> Option<String> {
    POLICY.with(|p| {
        let policy = p.borrow();
        let policy = policy.as_ref().filter(|p| !p.permissions.all)?;
        let target = resolve(path);
        let mut roots = vec![policy.context.run_dir_path()];
        roots.extend(policy.permissions.read.iter().cloned());
        roots.extend(policy.permissions.write.iter().cloned());
        if inside(&target, &roots) {
            return None;
        }
        Some(format!(
            "{op}: reading {} is not allowed: a script reads only its own folder, the module \
             folder, its run folder and the paths named on the command line \
             (allow it with --allow-read {}, or --allow-all)",
            target.display(),
            folder_of(&target).display()
        ))
    })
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
        Err(error(format!(
            "{op}: {name:?} must be a relative file name without `..`"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::context::Settings;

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
