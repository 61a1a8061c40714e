//! What posefuse writes: the exports, one file per format (`export` chooses), the output
//! folder's staging and commit (`outputs`), the summary, overlay pictures and which way is up.

pub mod bvh;
pub mod c3d;
pub mod export;
pub mod outputs;
pub mod overlay;
pub mod poses_json;
pub mod report;
pub mod up;
pub mod viewer;

use crate::error::{Error, Result};
use std::path::Path;

/// Writes `path` whole or not at all (a temporary name, then a rename).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    // Write to a temporary name and rename, so that an interrupted run never leaves half a file.
    let tmp = temporary_name(path);
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// A hidden name beside `path` for writing it before it is renamed into place: this process's
/// own (`.poses.json.posefuse-<pid>.tmp`), so no user's file and no other run's is written over.
pub(crate) fn temporary_name(path: &Path) -> std::path::PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.posefuse-{}.tmp", std::process::id()))
}
