//! What posefuse writes: the exports, one file per format (`export` chooses), the output
//! folder's staging and commit (`outputs`), the summary, overlay pictures and which way is up.

pub mod bvh;
pub mod c3d;
pub mod export;
mod lock;
pub mod outputs;
mod record;
pub mod overlay;
pub mod poses_json;
pub mod report;
pub mod up;
pub mod viewer;

use crate::error::{Error, Result};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes `path` whole or not at all: to a new temporary file beside it (`create_beside`),
/// then renamed over it. The rename replaces a link at `path`; it never writes through one.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let (tmp, mut file) = create_beside(path, "tmp")?;
    let written = file.write_all(bytes).map_err(|e| Error::io(&tmp, e)).and_then(|_| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// A new, empty file beside `path` named `.<name>.posefuse-<pid>-<n>.<ext>`, created
/// exclusively: never an existing file and never through a link planted under that name
/// (O_EXCL); a name that is taken is passed over for the next `n`.
pub(crate) fn create_beside(path: &Path, ext: &str) -> Result<(PathBuf, File)> {
    make_beside(path, ext, |candidate| std::fs::OpenOptions::new().write(true).create_new(true).open(candidate))
}

/// `make` of the first free name `.<name>.posefuse-<pid>-<n>.<ext>` beside `path`: `make` must
/// fail with AlreadyExists where the name is taken (an exclusive create, a hard link).
pub(crate) fn make_beside<T>(path: &Path, ext: &str, mut make: impl FnMut(&Path) -> std::io::Result<T>) -> Result<(PathBuf, T)> {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut last = None;
    for _ in 0..1000 {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let candidate = path.with_file_name(format!(".{name}.posefuse-{}-{n}.{ext}", std::process::id()));
        match make(&candidate) {
            Ok(made) => return Ok((candidate, made)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((candidate, e)),
            Err(e) => return Err(Error::io(candidate, e)),
        }
    }
    let (p, e) = last.expect("at least one try");
    Err(Error::io(p, e))
}

/// `path` opened to append (created where `create`), refusing a link: what posefuse appends
/// to is a file in the output folder, never one a link there points at.
pub fn open_append(path: &Path, create: bool) -> Result<File> {
    let mut o = std::fs::OpenOptions::new();
    o.append(true).create(create);
    no_follow(&mut o);
    refuse_link(path)?;
    o.open(path).map_err(|e| link_error(path, e))
}

/// `path` opened to read and write in place (`live` cuts a torn last line), refusing a link.
pub fn open_in_place(path: &Path) -> Result<File> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true).write(true);
    no_follow(&mut o);
    refuse_link(path)?;
    o.open(path).map_err(|e| link_error(path, e))
}

#[cfg(unix)]
pub(crate) fn no_follow(o: &mut std::fs::OpenOptions) {
    use std::os::unix::fs::OpenOptionsExt;
    o.custom_flags(libc::O_NOFOLLOW);
}

#[cfg(not(unix))]
pub(crate) fn no_follow(_: &mut std::fs::OpenOptions) {}

/// Where the open cannot refuse a link itself, it is looked up first.
fn refuse_link(path: &Path) -> Result<()> {
    if !cfg!(unix) && std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(link_error(path, std::io::Error::other("a link")));
    }
    Ok(())
}

/// An open that failed on a link (ELOOP under O_NOFOLLOW; elsewhere looked up) said as such.
pub(crate) fn link_error(path: &Path, e: std::io::Error) -> Error {
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        return Error::input(path.display(), "is a link: posefuse writes only files of its own in the output folder, never through a link (remove the link or choose another output folder)");
    }
    Error::io(path, e)
}
