//! Atomic file writes, shared by every command that writes a file (models, CSV outputs,
//! figures): the bytes go to a temporary file beside the target, created with `create_new`
//! (never through an existing file or symlink) under an unpredictable name, synced, then
//! renamed over the target, and the folder is synced. A failure at any step removes the
//! temporary file and leaves the target as it was: the old file or none, never a part.
//!
//! A process killed between creating and renaming its temporary file leaves it behind; the
//! next write to the same target removes such files of processes that no longer run.
//!
//! The new file keeps the replaced file's mode (a 0600 model stays 0600) and, where the
//! process may, its owner; a target that is a symlink is followed and its target replaced
//! (the link stays).
//!
//! For fault-injection tests, `VCTX_TEST_FAULT=enospc` makes every write fail as a full disk
//! would, after the temporary file was created.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The prefix of the temporary files of `name`: `.{name}.tmp-`.
fn temp_prefix(name: &str) -> String {
    format!(".{name}.tmp-")
}

/// 64 unpredictable bits: std's per-process random hash keys mixed with the time.
fn random_tag() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish()
}

/// Whether process `pid` still runs (Linux: its `/proc` entry; elsewhere assumed to run, so
/// nothing is removed).
fn alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    !proc.is_dir() || proc.join(pid.to_string()).exists()
}

/// Removes temporary files of `name` in `dir` left by processes that no longer run (only
/// regular files, never a symlink or a folder).
fn clean_stale(dir: &Path, name: &str) {
    let prefix = temp_prefix(name);
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        let regular = e.file_type().is_ok_and(|t| t.is_file());
        if regular && pid != std::process::id() && !alive(pid) {
            let path = e.path();
            match std::fs::remove_file(&path) {
                Ok(()) => log::info!("removed the stale temporary file {}", path.display()),
                Err(err) => log::warn!("cannot remove {}: {err}", path.display()),
            }
        }
    }
}

fn injected_fault() -> Option<std::io::Error> {
    match std::env::var("VCTX_TEST_FAULT").as_deref() {
        Ok("enospc") => Some(std::io::Error::from_raw_os_error(28)),
        _ => None,
    }
}

/// The file a write to `path` replaces: `path` itself, or, when `path` is a symlink, the file
/// it points to (followed to the end; a dangling link's target is created), so that a model
/// reached through a link is updated where it lives and the link stays a link.
fn write_target(path: &Path) -> Result<PathBuf> {
    let mut target = path.to_path_buf();
    // At most 40 links, as the kernel's ELOOP limit.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&target) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&target).map_err(|e| Error::io(&target, e))?;
                target = match target.parent() {
                    Some(dir) => dir.join(link),
                    None => link,
                };
            }
            _ => return Ok(target),
        }
    }
    Err(Error::io(
        path,
        std::io::Error::other("too many levels of symbolic links"),
    ))
}

/// Creates the temporary file: with the mode of the file it replaces when there is one (a
/// 0600 model stays 0600, from the first byte on), else the umask's.
fn create_temp(tmp: &Path, replaced: Option<&std::fs::Metadata>) -> std::io::Result<std::fs::File> {
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    if let Some(m) = replaced {
        use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
        opts.mode(m.permissions().mode() & 0o7777);
    }
    let f = opts.open(tmp)?;
    #[cfg(unix)]
    if let Some(m) = replaced {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        // The umask applies to create's mode: set it exactly. The owner is kept where this
        // process may (root, or a group it is in); elsewhere the file is the writer's.
        let mode = std::fs::Permissions::from_mode(m.permissions().mode() & 0o7777);
        if let Err(e) = f.set_permissions(mode) {
            let _ = std::fs::remove_file(tmp);
            return Err(e);
        }
        let _ = std::os::unix::fs::fchown(&f, Some(m.uid()), Some(m.gid()));
    }
    Ok(f)
}

/// Writes `bytes` to `path` atomically (module docs). Errors name `path`. The new file keeps
/// the mode (and, where permitted, the owner) of the file it replaces; a `path` that is a
/// symlink is followed, and its target replaced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let target = write_target(path)?;
    let path = target.as_path();
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| Error::invalid("output path", path.display(), "a path naming a file"))?;
    clean_stale(dir, &name);
    let tmp: PathBuf = dir.join(format!(
        "{}{}-{:016x}",
        temp_prefix(&name),
        std::process::id(),
        random_tag()
    ));
    let replaced = std::fs::metadata(path).ok().filter(|m| m.is_file());
    let mut f = create_temp(&tmp, replaced.as_ref()).map_err(|e| Error::io(&tmp, e))?;
    let write = || -> std::io::Result<()> {
        if let Some(e) = injected_fault() {
            return Err(e);
        }
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // The rename itself is durable once the folder is synced (not possible everywhere).
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    };
    // From here on the temporary file is ours: any failure removes it.
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}
