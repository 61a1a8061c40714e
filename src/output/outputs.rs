//! A run's output files as one transaction. Every path is checked before the reconstruction
//! starts (`check`: not an input, not inside an input folder, a file where a file goes and a
//! folder where a folder goes); each file is written to a hidden temporary name beside its
//! target as it is made (`stage`), and only when all are made are they renamed into place
//! together (`commit`). A run that fails on the way changes nothing: its temporary files are
//! removed.
//!
//! What a run wrote into its output folders (`own`: `--out-dir`, `--overlay`) is listed in each
//! folder's `MANIFEST`; the next run into the folder removes the files of that list it does not
//! write again (the `person_3.trc` of a run with more people), and no other file: a user's own
//! files are never touched.

use crate::error::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The list of the files posefuse wrote into a folder, one name per line.
const MANIFEST: &str = ".posefuse-written";

/// The names a folder's `MANIFEST` lists: the files posefuse wrote there.
pub fn written_by_posefuse(dir: &Path) -> BTreeSet<String> {
    std::fs::read_to_string(dir.join(MANIFEST)).unwrap_or_default().lines().filter(|l| !l.is_empty()).map(str::to_string).collect()
}

/// What an input reads: files no output may overwrite, folders no output may be written
/// into (a keypoint folder is read by listing it).
#[derive(Clone, Debug, Default)]
pub struct InputPaths {
    pub files: Vec<PathBuf>,
    pub folders: Vec<PathBuf>,
}

/// The staged files of one run, and the inputs no output may overwrite.
pub struct Outputs {
    /// Input files no output may be, and input folders no output may be inside.
    files: Vec<PathBuf>,
    folders: Vec<PathBuf>,
    /// (temporary file, target), in the order staged.
    staged: Vec<(PathBuf, PathBuf)>,
    /// The folders the run writes as a whole (`own`), whose `MANIFEST` it keeps.
    owned: BTreeSet<PathBuf>,
    /// Folders `stage` made, outermost first: a run that fails removes them again (when empty).
    created: Vec<PathBuf>,
}

/// `path` made absolute with its folder resolved (the file itself need not exist).
fn resolved(path: &Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    match (abs.parent(), abs.file_name()) {
        (Some(dir), Some(name)) => dir.canonicalize().map(|d| d.join(name)).unwrap_or(abs),
        _ => abs,
    }
}

/// The folder `file` is in, as `resolved` gives it.
fn folder_of(file: &Path) -> PathBuf {
    match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => resolved(d),
        _ => resolved(Path::new(".")),
    }
}

impl Outputs {
    /// `inputs`: what the run reads.
    pub fn new(inputs: &InputPaths) -> Outputs {
        let resolve = |v: &[PathBuf]| v.iter().map(|p| p.canonicalize().unwrap_or_else(|_| resolved(p))).collect();
        Outputs { files: resolve(&inputs.files), folders: resolve(&inputs.folders), staged: Vec::new(), owned: BTreeSet::new(), created: Vec::new() }
    }

    /// Can the run write `path` (`is_dir`: a folder it writes into)? Errors name the path and
    /// what is wrong, before anything is computed.
    pub fn check(&self, path: &Path, is_dir: bool) -> Result<()> {
        let at = resolved(path);
        for input in self.files.iter().chain(&self.folders) {
            if at == *input {
                return Err(Error::input(path.display(), format!("this output is the input {}: choose another output path", input.display())));
            }
        }
        if let Some(input) = self.folders.iter().find(|f| at.starts_with(f)) {
            return Err(Error::input(path.display(), format!("this output is inside the input folder {}, which is read by listing it: choose another output path", input.display())));
        }
        match (is_dir, std::fs::metadata(path)) {
            (true, Ok(m)) if !m.is_dir() => Err(Error::input(path.display(), "the output folder is an existing file")),
            (false, Ok(m)) if m.is_dir() => Err(Error::input(path.display(), "the output file is an existing folder")),
            _ => Ok(()),
        }
    }

    /// `dir` is the run's output folder: at `commit` what an earlier run wrote there and this
    /// one does not is removed (`MANIFEST`). A file named on its own (`--out`) elsewhere
    /// leaves its folder's other files alone.
    pub fn own(&mut self, dir: &Path) -> Result<()> {
        self.check(dir, true)?;
        self.owned.insert(resolved(dir));
        Ok(())
    }

    /// Writes `bytes` to a temporary name beside `path` (creating its folder), to be renamed to
    /// `path` at `commit`.
    pub fn stage(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.check(path, false)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            let missing: Vec<PathBuf> = dir.ancestors().take_while(|d| !d.as_os_str().is_empty() && !d.exists()).map(Path::to_path_buf).collect();
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            self.created.extend(missing.into_iter().rev());
        }
        let tmp = super::temporary_name(path);
        std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// Renames every staged file into place, then in each owned folder removes the files the
    /// previous run listed in its `MANIFEST` that this run did not write, and lists this run's.
    /// Returns the files, in the order staged.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let staged = std::mem::take(&mut self.staged);
        self.created.clear();
        let mut by_folder: BTreeMap<PathBuf, BTreeSet<String>> = BTreeMap::new();
        for dir in &self.owned {
            by_folder.insert(dir.clone(), BTreeSet::new());
        }
        for (_, target) in &staged {
            if let Some(names) = by_folder.get_mut(&folder_of(target)) {
                names.insert(target.file_name().unwrap_or_default().to_string_lossy().into_owned());
            }
        }
        for (k, (tmp, target)) in staged.iter().enumerate() {
            if let Err(e) = std::fs::rename(tmp, target) {
                staged[k..].iter().for_each(|(t, _)| drop(std::fs::remove_file(t)));
                return Err(Error::io(target, e));
            }
        }
        for (dir, names) in &by_folder {
            remove_dead_runs_temporaries(dir);
            let list = dir.join(MANIFEST);
            for old in written_by_posefuse(dir).iter().filter(|n| !names.contains(*n) && !n.contains(['/', '\\'])) {
                let p = dir.join(old);
                if std::fs::symlink_metadata(&p).is_ok_and(|m| m.is_file()) {
                    std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
                }
            }
            let text: String = names.iter().map(|n| format!("{n}\n")).collect();
            super::write_file(&list, text.as_bytes())?;
        }
        Ok(staged.into_iter().map(|s| s.1).collect())
    }
}

/// A run that ends without `commit` (an error) leaves nothing of its own: its temporaries
/// removed, and the folders it made for them where they are empty.
impl Drop for Outputs {
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
        for dir in self.created.iter().rev() {
            let _ = std::fs::remove_dir(dir);
        }
    }
}

/// The pid in a temporary name of `super::temporary_name` (`.poses.json.posefuse-123.tmp`).
fn temporary_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?.strip_suffix(".tmp")?;
    rest.rsplit_once(".posefuse-")?.1.parse().ok()
}

/// Removes from `dir` the temporary files of runs that were killed (their process is gone), so
/// a rerun after a killed job leaves the folder clean. Only where a process can be looked up
/// (Linux's /proc); elsewhere they stay, hidden.
fn remove_dead_runs_temporaries(dir: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(pid) = temporary_pid(&name).filter(|&p| p != std::process::id() && !Path::new(&format!("/proc/{p}")).exists()) {
            log::info!("{}: removed a temporary file of a run that did not finish (process {pid})", e.path().display());
            let _ = std::fs::remove_file(e.path());
        }
    }
}

