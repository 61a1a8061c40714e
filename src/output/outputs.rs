//! A run's output files as one transaction. Every path is checked before the reconstruction
//! starts (`check`: not an input, not inside an input folder, a file where a file goes and a
//! folder where a folder goes, no file twice); each file is written to a new hidden temporary
//! beside its target as it is made (`stage`), and only when all are made are they put in place
//! (`commit`), all or none: the old files are kept as backups until every rename has
//! succeeded, and put back when one fails.
//!
//! The folders a run writes as a whole (`own`: `--out-dir`, `--overlay`) are held by one run
//! at a time (`lock`), hold a journal of the run in progress (a killed run's is undone by the
//! next: `record::recover`) and the record of the last run's files, each with its size and
//! CRC-32: the next run removes the files of that record it does not write again (the
//! `person_3.trc` of a run with more people) while they are still what posefuse wrote, and no
//! other file. Nothing is written through a link: temporaries are created exclusively, a
//! rename replaces a link instead of following it, and a sub-folder of an owned folder that
//! leads out of it is refused.

use super::lock::FolderLock;
use super::record::{self, Entry, Journal, RECORD, Written};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What an input reads: files no output may overwrite, folders no output may be written
/// into (a keypoint folder is read by listing it).
#[derive(Clone, Debug, Default)]
pub struct InputPaths {
    pub files: Vec<PathBuf>,
    pub folders: Vec<PathBuf>,
}

/// One file made and not yet in place.
struct Staged {
    tmp: PathBuf,
    target: PathBuf,
    /// `target`'s folder, resolved.
    folder: PathBuf,
    written: Written,
}

/// A folder the run writes as a whole: held, with its journal.
struct Owned {
    /// As given, made absolute (a link in it not followed): where a staged file lies in it.
    given: PathBuf,
    journal: Journal,
    _lock: FolderLock,
}

/// The staged files of one run, and the inputs no output may overwrite.
pub struct Outputs {
    /// Input files no output may be, and input folders no output may be inside.
    files: Vec<PathBuf>,
    folders: Vec<PathBuf>,
    staged: Vec<Staged>,
    /// By resolved path.
    owned: BTreeMap<PathBuf, Owned>,
    /// Folders the run made, outermost first: a run that fails removes them again (when empty).
    created: Vec<PathBuf>,
    /// Tests: the rename of this staged file fails, as an immutable target's would.
    #[cfg(test)]
    fail_rename_at: Option<usize>,
}

/// `path` made absolute with every link in it resolved, as far as it exists (a link that
/// points at nothing yet followed too): two names of one place compare equal.
pub fn resolved(path: &Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let (mut p, mut tail) = (abs.clone(), Vec::new());
    for _ in 0..64 {
        if let Ok(c) = p.canonicalize() {
            return tail.iter().rev().fold(c, |acc, n: &std::ffi::OsString| acc.join(n));
        }
        match std::fs::read_link(&p) {
            Ok(target) => p = p.parent().map_or(target.clone(), |d| d.join(&target)),
            Err(_) => match (p.parent(), p.file_name()) {
                (Some(d), Some(n)) => {
                    tail.push(n.to_os_string());
                    p = d.to_path_buf();
                }
                _ => break,
            },
        }
    }
    abs
}

/// The folder `file` is in, every link in its path resolved where it exists.
fn folder_of(file: &Path) -> PathBuf {
    let dir = match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    dir.canonicalize().unwrap_or_else(|_| resolved(dir))
}

/// The folder entry `path` names: its folder resolved, its name as it is.
fn entry_of(path: &Path) -> PathBuf {
    folder_of(path).join(path.file_name().unwrap_or_default())
}

fn name_of(path: &Path) -> String {
    path.file_name().unwrap_or_default().to_string_lossy().into_owned()
}

/// An old file kept until the commit is done.
struct Backup {
    backup: PathBuf,
    of: PathBuf,
    /// Still at `of` too (a hard link), or moved away from it.
    linked: bool,
}

/// Keeps the file at `path` under a new hidden name beside it: a hard link where the file
/// system makes one (`path` stays in place until the new file replaces it), else moved there.
fn keep_backup(path: &Path) -> Result<Backup> {
    if let Ok((backup, ())) = super::make_beside(path, "old", |candidate| std::fs::hard_link(path, candidate)) {
        return Ok(Backup { backup, of: path.to_path_buf(), linked: true });
    }
    let (backup, file) = super::create_beside(path, "old")?;
    drop(file);
    std::fs::rename(path, &backup).map_err(|e| Error::io(path, e))?;
    Ok(Backup { backup, of: path.to_path_buf(), linked: false })
}

impl Outputs {
    /// `inputs`: what the run reads.
    pub fn new(inputs: &InputPaths) -> Outputs {
        let resolve = |v: &[PathBuf]| v.iter().map(|p| p.canonicalize().unwrap_or_else(|_| resolved(p))).collect();
        Outputs {
            files: resolve(&inputs.files),
            folders: resolve(&inputs.folders),
            staged: Vec::new(),
            owned: BTreeMap::new(),
            created: Vec::new(),
            #[cfg(test)]
            fail_rename_at: None,
        }
    }

    /// Can the run write `path` (`is_dir`: a folder it writes into)? Errors name the path and
    /// what is wrong, before anything is computed.
    pub fn check(&self, path: &Path, is_dir: bool) -> Result<()> {
        // A file is its folder's entry (a rename replaces a link there, never follows it).
        let at = if is_dir { resolved(path) } else { entry_of(path) };
        for input in self.files.iter().chain(&self.folders) {
            if at == *input {
                return Err(Error::input(path.display(), format!("this output is the input {}: choose another output path", input.display())));
            }
        }
        if let Some(input) = self.folders.iter().find(|f| at.starts_with(f)) {
            return Err(Error::input(path.display(), format!("this output is inside the input folder {}, which is read by listing it: choose another output path", input.display())));
        }
        if !is_dir {
            self.owner_of(path, &folder_of(path))?;
        }
        if !is_dir && self.staged.iter().any(|s| entry_of(&s.target) == at) {
            return Err(Error::input(path.display(), "this run writes this file twice (an --out that is one of the exports' files?): choose another output path"));
        }
        match (is_dir, std::fs::metadata(path)) {
            (true, Ok(m)) if !m.is_dir() => Err(Error::input(path.display(), "the output folder is an existing file")),
            (false, Ok(m)) if m.is_dir() => Err(Error::input(path.display(), "the output file is an existing folder")),
            _ => Ok(()),
        }
    }

    /// Makes `dir` and the folders above it that are missing, noting them for removal on failure.
    fn make_folder(&mut self, dir: &Path) -> Result<()> {
        let missing: Vec<PathBuf> = dir.ancestors().take_while(|d| !d.as_os_str().is_empty() && std::fs::symlink_metadata(d).is_err()).map(Path::to_path_buf).collect();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        self.created.extend(missing.into_iter().rev());
        Ok(())
    }

    /// `dir` is the run's output folder: it is made, held (a second run into it is refused),
    /// what a killed run left there undone, and at `commit` what an earlier run wrote there
    /// and this one does not is removed. A file named on its own (`--out`) elsewhere leaves its
    /// folder's other files alone.
    pub fn own(&mut self, dir: &Path) -> Result<()> {
        self.check(dir, true)?;
        self.make_folder(dir)?;
        let key = dir.canonicalize().map_err(|e| Error::io(dir, e))?;
        if self.owned.contains_key(&key) {
            return Ok(());
        }
        // A folder inside another owned one (detect's camera folders) must not lead out of it.
        self.owner_of(&dir.join("."), &key)?;
        let lock = FolderLock::take(dir)?;
        if let Some(said) = record::recover(dir)? {
            log::warn!("{said}");
        }
        let journal = Journal::create(dir)?;
        let given = std::path::absolute(dir).unwrap_or_else(|_| dir.to_path_buf());
        self.owned.insert(key, Owned { given, journal, _lock: lock });
        Ok(())
    }

    /// The owned folder `path` lies in as given, if any; an error where its folder, resolved,
    /// lies outside it (a link in the output folder to elsewhere).
    fn owner_of(&self, path: &Path, folder: &Path) -> Result<Option<PathBuf>> {
        let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        let Some((key, _)) = self.owned.iter().filter(|(_, o)| abs.starts_with(&o.given)).max_by_key(|(_, o)| o.given.components().count()) else { return Ok(None) };
        if !folder.starts_with(key) {
            return Err(Error::input(path.display(), format!("its folder leads out of the output folder {} through a link: posefuse writes only inside it", key.display())));
        }
        Ok(self.owned.contains_key(folder).then(|| folder.to_path_buf()))
    }

    /// Writes `bytes` to a new temporary beside `path` (making its folder), to be put in place
    /// at `commit`.
    pub fn stage(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.check(path, false)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            self.make_folder(dir)?;
        }
        let folder = folder_of(path);
        let owner = self.owner_of(path, &folder)?;
        let (tmp, mut file) = super::create_beside(path, "tmp")?;
        if let Some(o) = owner.and_then(|k| self.owned.get_mut(&k)) {
            o.journal.add(&Entry::Temporary(name_of(&tmp)))?;
        }
        let staged = Staged { tmp: tmp.clone(), target: path.to_path_buf(), folder, written: Written::of(bytes) };
        self.staged.push(staged);
        file.write_all(bytes).map_err(|e| Error::io(&tmp, e))
    }

    /// Puts every staged file in place, all or none, with each owned folder's new record;
    /// removes the files of its old record this run did not write again that are still what
    /// posefuse wrote. Returns the files, in the order staged.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let mut records: BTreeMap<PathBuf, BTreeMap<String, Written>> = self.owned.keys().map(|k| (k.clone(), BTreeMap::new())).collect();
        for s in &self.staged {
            if let Some(r) = records.get_mut(&s.folder) {
                r.insert(name_of(&s.target), s.written);
            }
        }
        let made = self.staged.len();
        let mut stale = Vec::new();
        for (dir, names) in &records {
            stale.extend(self.stale_files(dir, names));
            let path = self.owned[dir].given.join(RECORD);
            self.stage(&path, record::record_text(names).as_bytes())?;
        }
        self.put_in_place(&stale)?;
        self.created.clear();
        Ok(std::mem::take(&mut self.staged).into_iter().take(made).map(|s| s.target).collect())
    }

    /// The files of `dir`'s old record that this run does not write again and that are still
    /// what posefuse wrote; those changed since are kept and said.
    fn stale_files(&self, dir: &Path, names: &BTreeMap<String, Written>) -> Vec<PathBuf> {
        let given = &self.owned[dir].given;
        let (mut stale, mut kept) = (Vec::new(), Vec::new());
        for (name, was) in record::read_record(dir) {
            if names.contains_key(&name) || name == RECORD || name.is_empty() || name.contains(['/', '\\']) || name == "." || name == ".." {
                continue;
            }
            let p = given.join(&name);
            match was {
                Some(w) if w.matches(&p) => stale.push(p),
                _ if std::fs::symlink_metadata(&p).is_ok() => kept.push(name),
                _ => {}
            }
        }
        if !kept.is_empty() {
            log::warn!("{}: kept {} that an earlier run wrote and this one does not, as it changed since (or an older posefuse wrote it): {}", given.display(), if kept.len() == 1 { "a file" } else { "files" }, kept.join(", "));
        }
        stale
    }

    fn journal_of(&mut self, folder: &Path) -> Option<&mut Journal> {
        self.owned.get_mut(folder).map(|o| &mut o.journal)
    }

    /// The commit proper: every old file kept as a backup (a stale one moved to its backup),
    /// then every temporary renamed over its target; a failure puts every old file back.
    fn put_in_place(&mut self, stale: &[PathBuf]) -> Result<()> {
        let mut backups: Vec<Option<Backup>> = Vec::new();
        let mut moved_stale: Vec<Backup> = Vec::new();
        let mut placed = 0;
        let result = (|| -> Result<()> {
            for k in 0..self.staged.len() {
                let (target, folder, written) = (self.staged[k].target.clone(), self.staged[k].folder.clone(), self.staged[k].written);
                let backup = if std::fs::symlink_metadata(&target).is_ok() { Some(keep_backup(&target)?) } else { None };
                let entry = match &backup {
                    Some(b) => Entry::Backup { backup: name_of(&b.backup), of: name_of(&target) },
                    None => Entry::New { name: name_of(&target), written },
                };
                backups.push(backup);
                if let Some(j) = self.journal_of(&folder) {
                    j.add(&entry)?;
                }
            }
            for p in stale {
                let b = keep_backup(p)?;
                let entry = Entry::Backup { backup: name_of(&b.backup), of: name_of(p) };
                let linked = b.linked;
                moved_stale.push(b);
                if let Some(j) = self.journal_of(&folder_of(p)) {
                    j.add(&entry)?;
                }
                if linked {
                    std::fs::remove_file(p).map_err(|e| Error::io(p, e))?;
                }
            }
            for k in 0..self.staged.len() {
                #[cfg(test)]
                if self.fail_rename_at == Some(k) {
                    return Err(Error::io(&self.staged[k].target, std::io::Error::from(std::io::ErrorKind::PermissionDenied)));
                }
                let s = &self.staged[k];
                std::fs::rename(&s.tmp, &s.target).map_err(|e| Error::io(&s.target, e))?;
                placed += 1;
            }
            Ok(())
        })();
        match result {
            Ok(()) => {
                for o in self.owned.values_mut() {
                    o.journal.add(&Entry::Done)?;
                }
                for b in backups.iter().flatten().chain(&moved_stale) {
                    let _ = std::fs::remove_file(&b.backup);
                }
                Ok(())
            }
            Err(e) => {
                // Back as they were: the placed files' old ones restored (or the new ones
                // removed where there was none), the stale ones moved back; the temporaries not
                // placed are removed by Drop.
                for (s, b) in self.staged.iter().zip(&backups).take(placed) {
                    let _ = match b {
                        Some(b) => std::fs::rename(&b.backup, &s.target),
                        None => std::fs::remove_file(&s.target),
                    };
                }
                for b in backups.iter().skip(placed).flatten().chain(&moved_stale) {
                    let _ = if b.linked && std::fs::symlink_metadata(&b.of).is_ok() { std::fs::remove_file(&b.backup) } else { std::fs::rename(&b.backup, &b.of) };
                }
                self.staged.drain(..placed);
                Err(e)
            }
        }
    }
}

/// A run that ends without `commit` (an error) leaves nothing of its own: its temporaries and
/// journals removed, its locks released, and the folders it made removed where empty.
impl Drop for Outputs {
    fn drop(&mut self) {
        for s in &self.staged {
            let _ = std::fs::remove_file(&s.tmp);
        }
        let owned = std::mem::take(&mut self.owned);
        let given: Vec<PathBuf> = owned.values().map(|o| o.given.clone()).collect();
        for o in owned.into_values() {
            o.journal.remove();
        }
        for dir in self.created.iter().rev() {
            if given.iter().any(|g| g == &std::path::absolute(dir).unwrap_or_else(|_| dir.clone())) {
                let _ = std::fs::remove_file(dir.join(super::lock::LOCK));
            }
            let _ = std::fs::remove_dir(dir);
        }
    }
}

#[cfg(test)]
mod tests;
