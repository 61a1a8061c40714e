//! One writer per output folder: a run holds an advisory lock on the folder's `LOCK` file from
//! before it writes there until it ends (the operating system releases it when the process
//! ends, however it ends). A second run into the folder is refused, naming the first. Whether
//! the writer of a staging journal is alive is the lock's to say, not a process id's (a run in
//! another pid namespace, a container sharing the folder, has ids this one cannot look up).

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::Path;

pub const LOCK: &str = ".posefuse-lock";

/// The held lock of one folder; released when dropped.
pub struct FolderLock {
    _file: File,
}

impl FolderLock {
    /// Takes `dir`'s lock (the folder must exist), or says who holds it.
    pub fn take(dir: &Path) -> Result<FolderLock> {
        let path = dir.join(LOCK);
        let mut o = std::fs::OpenOptions::new();
        o.read(true).write(true).create(true).truncate(false);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.custom_flags(libc::O_NOFOLLOW);
        }
        let mut file = o.open(&path).map_err(|e| super::link_error(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let who = holder.trim().parse::<u32>().map(|p| format!(" (process {p})")).unwrap_or_default();
                return Err(Error::input(dir.display(), format!("another posefuse run{who} is writing this folder: wait for it to end, or choose another output folder")));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        // Who holds it, for the message above; the lock itself is what counts.
        let _ = file.set_len(0).and_then(|_| file.rewind()).and_then(|_| write!(file, "{}", std::process::id()));
        Ok(FolderLock { _file: file })
    }
}
