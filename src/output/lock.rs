//! One writer per output folder: a run holds an advisory lock on the folder's `LOCK` file from
//! before it writes there until it ends (the operating system releases it when the process
//! ends, however it ends). A second run into the folder is refused. Whether
//! the writer of a staging journal is alive is the lock's to say, not a process id's (a run in
//! another pid namespace, a container sharing the folder, has ids this one cannot look up).

use crate::error::{Error, Result};
use std::fs::File;
use std::path::Path;

pub const LOCK: &str = ".posefuse-lock";

/// The held lock of one folder; released when dropped.
pub struct FolderLock {
    _file: File,
}

impl FolderLock {
    /// Takes `dir`'s lock (the folder must exist), or says that another run holds it.
    pub fn take(dir: &Path) -> Result<FolderLock> {
        let path = dir.join(LOCK);
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create(true).truncate(false);
        super::no_follow(&mut o);
        let file = o.open(&path).map_err(|e| super::link_error(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(Error::input(dir.display(), "another posefuse run is writing this folder: wait for it to end, or choose another output folder"));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        // The file stays empty: a run that fails changes nothing in the folder.
        Ok(FolderLock { _file: file })
    }
}
