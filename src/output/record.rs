//! What posefuse keeps in an output folder about its own files: the record of the last run's
//! files (`RECORD`: each name with its size and CRC-32, so that a file is removed only while it
//! is still what posefuse wrote), and the journal of a run in progress (`JOURNAL`: the
//! temporaries and backups it made, so that the next run can undo what a killed one left).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// The last run's files, one JSON object.
pub const RECORD: &str = ".posefuse-written";
/// A run's staging journal, JSON lines, removed when its commit is done or undone.
pub const JOURNAL: &str = ".posefuse-staging";

/// What posefuse wrote under a name: enough to tell whether the file is still that.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Written {
    pub bytes: u64,
    pub crc32: u32,
}

impl Written {
    pub fn of(bytes: &[u8]) -> Written {
        Written { bytes: bytes.len() as u64, crc32: crc32fast::hash(bytes) }
    }

    /// Whether `path` is a plain file (not a link) holding exactly what was written.
    pub fn matches(&self, path: &Path) -> bool {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.is_file() && m.len() == self.bytes => std::fs::read(path).is_ok_and(|b| crc32fast::hash(&b) == self.crc32),
            _ => false,
        }
    }
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct RecordFile {
    posefuse_written: u32,
    files: BTreeMap<String, Written>,
}

/// A folder's record: the files the last run wrote there. `None` for a name listed by an
/// older posefuse, which kept names only (its files are never removed: nothing says they are
/// still posefuse's).
pub fn read_record(dir: &Path) -> BTreeMap<String, Option<Written>> {
    // Only a plain file: a link there is not posefuse's record.
    if !std::fs::symlink_metadata(dir.join(RECORD)).is_ok_and(|m| m.is_file()) {
        return BTreeMap::new();
    }
    let Ok(text) = std::fs::read_to_string(dir.join(RECORD)) else { return BTreeMap::new() };
    match serde_json::from_str::<RecordFile>(&text) {
        Ok(r) => r.files.into_iter().map(|(k, v)| (k, Some(v))).collect(),
        Err(_) => text.lines().filter(|l| !l.is_empty() && !l.starts_with('{')).map(|l| (l.to_string(), None)).collect(),
    }
}

/// The record listing `files`.
pub fn record_text(files: &BTreeMap<String, Written>) -> String {
    serde_json::to_string_pretty(&RecordFile { posefuse_written: 2, files: files.clone() }).expect("a record serialises") + "\n"
}

/// One line of a journal: names are of files in the journal's folder.
#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Entry {
    /// A temporary this run created (exclusively: it is the run's own).
    Temporary(String),
    /// The old file `of`, kept as `backup` until the commit is done.
    Backup { backup: String, of: String },
    /// A file this run is about to place where none was (removed if the commit is undone).
    New { name: String, written: Written },
    /// Every file is in place: what is left is to remove the backups.
    Done,
}

/// A run's journal in one folder, appended to as the run goes (created exclusively).
pub struct Journal {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl Journal {
    pub fn create(dir: &Path) -> Result<Journal> {
        let path = dir.join(JOURNAL);
        let file = std::fs::OpenOptions::new().append(true).create_new(true).open(&path).map_err(|e| Error::io(&path, e))?;
        Ok(Journal { file, path })
    }

    /// Appends `entry` before the step it announces is taken. Written, not synced: what it
    /// guards against is a run killed, whose writes the system keeps (not a power cut), and a
    /// sync per file would cost `detect` seconds over thousands of files.
    pub fn add(&mut self, entry: &Entry) -> Result<()> {
        let line = serde_json::to_string(entry).expect("an entry serialises") + "\n";
        self.file.write_all(line.as_bytes()).map_err(|e| Error::io(&self.path, e))
    }

    pub fn remove(self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Undoes what a run that did not finish left in `dir` (its lock is held, so the journal's
/// writer has ended): before its commit was done, its backups are put back and its
/// temporaries removed; after, only its backups are removed. Returns what was done, for one
/// line of log; `None` without a journal.
pub fn recover(dir: &Path) -> Result<Option<String>> {
    let path = dir.join(JOURNAL);
    if std::fs::symlink_metadata(&path).is_ok_and(|m| !m.is_file()) {
        return Err(Error::input(path.display(), "is not a journal posefuse wrote (a link or a folder): remove it"));
    }
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(&path, e)),
    };
    // A torn last line is a step that was not taken.
    let entries: Vec<Entry> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let done = entries.iter().any(|e| matches!(e, Entry::Done));
    let plain = |n: &str| !n.is_empty() && !n.contains(['/', '\\']) && n != "." && n != "..";
    let (mut restored, mut removed) = (0, 0);
    for e in &entries {
        match e {
            Entry::Temporary(t) if plain(t) => removed += usize::from(std::fs::remove_file(dir.join(t)).is_ok()),
            Entry::Backup { backup, of } if plain(backup) && plain(of) => {
                let b = dir.join(backup);
                if done {
                    removed += usize::from(std::fs::remove_file(&b).is_ok());
                } else if std::fs::symlink_metadata(&b).is_ok() {
                    std::fs::rename(&b, dir.join(of)).map_err(|e| Error::io(dir.join(of), e))?;
                    restored += 1;
                }
            }
            Entry::New { name, written } if plain(name) && !done => {
                let p = dir.join(name);
                if written.matches(&p) {
                    removed += usize::from(std::fs::remove_file(&p).is_ok());
                }
            }
            _ => {}
        }
    }
    std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
    let what = if done { "finished its commit" } else { "was stopped before its commit: the earlier files are back" };
    Ok(Some(format!("{}: a run that did not finish {what} ({restored} restored, {removed} of its temporary files removed)", dir.display())))
}
