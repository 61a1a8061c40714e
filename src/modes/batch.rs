//! Many recordings in one job, or across a cluster's job array: the manifest, which entries a
//! shard runs, and when an entry's outputs are already there.
//!
//! A manifest lists recordings, each with its output folder and its input (`scene`, or
//! `calib` + `detections`), plus `reconstruct` options shared by all (`options`) or its own.
//! As TOML:
//!
//! ```toml
//! options = ["--export", "json,csv", "--hypotheses", "32"]
//!
//! [[recording]]
//! name = "take1"                 # default: the output folder's name
//! calib = "take1/Calib.toml"     # paths relative to the manifest's folder
//! detections = "take1/pose"
//! out_dir = "out/take1"
//! options = ["--fps", "29.97"]
//! ```
//!
//! or as CSV (a file named `*.csv`): a header row naming the same keys as columns, in any
//! order, one row per recording; empty cells are absent keys, and `options` is split at
//! whitespace (paths have columns of their own):
//!
//! ```text
//! name,calib,detections,out_dir,options
//! take1,take1/Calib.toml,take1/pose,out/take1,--fps 29.97
//! ```
//!
//! Options given to `posefuse batch` after `--` are shared by every entry, after the
//! manifest's own shared ones.
//!
//! Shard `i` of `n` runs entry k when k mod n == i. posefuse starts no scheduler: the index
//! and count come from `--shard I/N`, else from a Slurm job array (`SLURM_ARRAY_TASK_ID` minus
//! `SLURM_ARRAY_TASK_MIN`, and `SLURM_ARRAY_TASK_COUNT`), else a Kubernetes Indexed Job
//! (`JOB_COMPLETION_INDEX`, with the count given as `--shard-count`), else 0 of 1.

use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Each entry's record in its output folder: the options it ran with and its summary.
pub const RECORD: &str = "posefuse-batch.json";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    #[serde(default)]
    options: Vec<String>,
    #[serde(default)]
    recording: Vec<EntryFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    name: Option<String>,
    out_dir: PathBuf,
    scene: Option<PathBuf>,
    calib: Option<PathBuf>,
    detections: Option<PathBuf>,
    videos: Option<PathBuf>,
    heatmaps: Option<PathBuf>,
    #[serde(default)]
    options: Vec<String>,
}

/// A CSV manifest's row: `EntryFile` with the options in one cell.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CsvRow {
    name: Option<String>,
    out_dir: Option<PathBuf>,
    scene: Option<PathBuf>,
    calib: Option<PathBuf>,
    detections: Option<PathBuf>,
    videos: Option<PathBuf>,
    heatmaps: Option<PathBuf>,
    options: Option<String>,
}

fn read_csv(path: &Path, text: &str) -> Result<ManifestFile> {
    let mut recording = Vec::new();
    for (k, row) in csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes()).deserialize::<CsvRow>().enumerate() {
        let row = row.map_err(|e| Error::input(path.display(), format!("invalid manifest: {e}")))?;
        // Row numbers as a spreadsheet shows them: the header is row 1.
        let out_dir = row.out_dir.ok_or_else(|| Error::input(path.display(), format!("row {} (recording {k}): no out_dir", k + 2)))?;
        let options = row.options.map(|o| o.split_whitespace().map(String::from).collect()).unwrap_or_default();
        recording.push(EntryFile { name: row.name, out_dir, scene: row.scene, calib: row.calib, detections: row.detections, videos: row.videos, heatmaps: row.heatmaps, options });
    }
    Ok(ManifestFile { options: Vec::new(), recording })
}

/// One recording of a manifest, its paths resolved against the manifest's folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub index: usize,
    pub name: String,
    pub out_dir: PathBuf,
    /// `reconstruct`'s command line for it (without the program name): the shared options,
    /// the entry's own, its input and `--out-dir`.
    pub args: Vec<String>,
}

impl Entry {
    /// What decides whether existing outputs are this entry's: its arguments and the version
    /// of posefuse (FNV-1a, 64 bits, hex).
    pub fn options_hash(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for part in std::iter::once(env!("CARGO_PKG_VERSION")).chain(self.args.iter().map(String::as_str)) {
            for b in part.bytes().chain([0]) {
                h ^= b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        }
        format!("{h:016x}")
    }
}

/// The entries of the manifest at `path` (CSV when named `*.csv`, else TOML), in order, each
/// with the options `shared` after the manifest's shared options.
pub fn read_manifest(path: &Path, shared: &[String]) -> Result<Vec<Entry>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let is_csv = path.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv"));
    let mut m = if is_csv {
        read_csv(path, &text)?
    } else {
        toml::from_str::<ManifestFile>(&text).map_err(|e| Error::input(path.display(), format!("invalid manifest: {}", crate::error::toml_reason(&text, &e))))?
    };
    if m.recording.is_empty() {
        return Err(Error::input(path.display(), if is_csv { "no rows after the header" } else { "no [[recording]] entries" }));
    }
    m.options.extend_from_slice(shared);
    // Absolute, so that a record's paths name the same files from any working folder.
    let base = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let base = std::path::absolute(base).map_err(|e| Error::io(base, e))?;
    let at = |p: &Path| base.join(p).to_string_lossy().into_owned();
    let mut out = Vec::new();
    let mut dirs = std::collections::BTreeMap::new();
    for (index, e) in m.recording.into_iter().enumerate() {
        let name = e.name.clone().unwrap_or_else(|| e.out_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| format!("entry {index}")));
        let bad = |msg: &str| Err(Error::input(path.display(), format!("recording {index} ({name}): {msg}")));
        let mut args: Vec<String> = m.options.iter().chain(&e.options).cloned().collect();
        if let Some(flag) = args.iter().find(|a| ["--out-dir", "--out", "--scene", "--calib", "--detections", "--videos", "--heatmaps", "--threads"].contains(&a.split('=').next().unwrap_or(""))) {
            return bad(&format!("{flag} is not an option here: give inputs and out_dir as the entry's keys, --threads to batch"));
        }
        match (&e.scene, &e.calib, &e.detections, &e.videos) {
            (Some(s), None, None, None) => args.extend(["--scene".into(), at(s)]),
            (None, Some(c), Some(d), None) => args.extend(["--calib".into(), at(c), "--detections".into(), at(d)]),
            (None, Some(c), None, Some(v)) => args.extend(["--calib".into(), at(c), "--videos".into(), at(v)]),
            _ => return bad("give either scene, or calib and detections, or calib and videos"),
        }
        if let Some(h) = &e.heatmaps {
            args.extend(["--heatmaps".into(), at(h)]);
        }
        let out_dir = base.join(&e.out_dir);
        if let Some(other) = dirs.insert(out_dir.clone(), index) {
            return bad(&format!("out_dir {} is recording {other}'s too", e.out_dir.display()));
        }
        args.extend(["--out-dir".into(), out_dir.to_string_lossy().into_owned()]);
        out.push(Entry { index, name, out_dir, args });
    }
    Ok(out)
}

/// Which shard this process is: (index, count).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
    /// Where it came from: "--shard", "slurm", "kubernetes" or "single".
    pub from: &'static str,
}

impl Shard {
    pub fn runs(&self, entry: &Entry) -> bool {
        entry.index % self.count == self.index
    }
}

/// "I/N".
pub fn parse_shard(s: &str) -> std::result::Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or_else(|| format!("{s:?} is not a shard like 0/4"))?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| format!("{s:?}: the index is not a number"))?, n.trim().parse().map_err(|_| format!("{s:?}: the count is not a number"))?);
    if n == 0 {
        return Err(format!("{s:?}: the count must be at least 1"));
    }
    if i >= n {
        return Err(format!("{s:?}: the index must be below the count (0/{n} .. {}/{n})", n - 1));
    }
    Ok((i, n))
}

/// The shard from `--shard`, else the environment `env` (a scheduler's variables; module doc).
pub fn shard(given: Option<(usize, usize)>, shard_count: Option<usize>, env: &dyn Fn(&str) -> Option<String>) -> Result<Shard> {
    if let Some((index, count)) = given {
        return Ok(Shard { index, count, from: "--shard" });
    }
    let num = |var: &str| -> Result<Option<usize>> {
        env(var).map(|v| v.trim().parse::<usize>().map_err(|_| Error::Config(format!("{var}={v:?} is not a number")))).transpose()
    };
    if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
        let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let count = num("SLURM_ARRAY_TASK_COUNT")?.or(shard_count).ok_or_else(|| Error::Config("SLURM_ARRAY_TASK_ID is set but not SLURM_ARRAY_TASK_COUNT: give --shard-count".into()))?;
        let index = id.checked_sub(min).filter(|&i| i < count).ok_or_else(|| Error::Config(format!("SLURM_ARRAY_TASK_ID {id} (min {min}) is not one of {count} tasks")))?;
        return Ok(Shard { index, count, from: "slurm" });
    }
    if let Some(index) = num("JOB_COMPLETION_INDEX")? {
        let count = shard_count.ok_or_else(|| Error::Config("JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job): give the job's completions as --shard-count".into()))?;
        if index >= count {
            return Err(Error::Config(format!("JOB_COMPLETION_INDEX {index} is not below --shard-count {count}")));
        }
        return Ok(Shard { index, count, from: "kubernetes" });
    }
    Ok(Shard { index: 0, count: shard_count.unwrap_or(1).max(1), from: "single" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_come_from_the_flag_then_slurm_then_kubernetes() {
        let none = |_: &str| None;
        assert_eq!(shard(Some((1, 3)), None, &none).unwrap(), Shard { index: 1, count: 3, from: "--shard" });
        assert_eq!(shard(None, None, &none).unwrap(), Shard { index: 0, count: 1, from: "single" });
        let slurm = |v: &str| match v {
            "SLURM_ARRAY_TASK_ID" => Some("5".into()),
            "SLURM_ARRAY_TASK_MIN" => Some("1".into()),
            "SLURM_ARRAY_TASK_COUNT" => Some("8".into()),
            _ => None,
        };
        assert_eq!(shard(None, None, &slurm).unwrap(), Shard { index: 4, count: 8, from: "slurm" });
        let k8s = |v: &str| (v == "JOB_COMPLETION_INDEX").then(|| "2".to_string());
        assert_eq!(shard(None, Some(4), &k8s).unwrap(), Shard { index: 2, count: 4, from: "kubernetes" });
        assert!(shard(None, None, &k8s).unwrap_err().to_string().contains("--shard-count"));
        assert!(shard(None, Some(2), &k8s).is_err());
        assert!(parse_shard("2/2").unwrap_err().contains("(0/2 .. 1/2)"));
        assert!(parse_shard("0/0").unwrap_err().contains("the count must be at least 1"));
        assert!(parse_shard("1-2").is_err());
        assert_eq!(parse_shard("1/2"), Ok((1, 2)));
    }

    #[test]
    fn manifests_resolve_paths_and_refuse_what_would_collide() {
        let dir = std::env::temp_dir().join(format!("posefuse-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = dir.join("m.toml");
        std::fs::write(&m, "options = [\"--export\", \"json,csv\"]\n[[recording]]\nscene = \"a\"\nout_dir = \"out/a\"\n[[recording]]\nname = \"b\"\ncalib = \"b/Calib.toml\"\ndetections = \"b/pose\"\nout_dir = \"out/b\"\noptions = [\"--fps\", \"30\"]\n[[recording]]\ncalib = \"c/Calib.toml\"\nvideos = \"c/videos\"\nout_dir = \"out/c\"\n").unwrap();
        let e = read_manifest(&m, &[]).unwrap();
        assert_eq!(e[0].name, "a");
        assert_eq!(e[1].args, ["--export", "json,csv", "--fps", "30", "--calib", &dir.join("b/Calib.toml").to_string_lossy(), "--detections", &dir.join("b/pose").to_string_lossy(), "--out-dir", &dir.join("out/b").to_string_lossy()]);
        assert_eq!(e[2].args[2..], ["--calib", &dir.join("c/Calib.toml").to_string_lossy(), "--videos", &dir.join("c/videos").to_string_lossy(), "--out-dir", &dir.join("out/c").to_string_lossy()]);
        assert_ne!(e[0].options_hash(), e[1].options_hash());
        for (body, says) in [
            ("[[recording]]\ncalib = \"c\"\ndetections = \"d\"\nvideos = \"v\"\nout_dir = \"o\"\n", "or calib and videos"),
            ("[[recording]]\nscene = \"a\"\nout_dir = \"o\"\n[[recording]]\nscene = \"b\"\nout_dir = \"o\"\n", "recording 0's too"),
            ("[[recording]]\nout_dir = \"o\"\n", "give either scene, or calib and detections"),
            ("[[recording]]\nscene = \"a\"\nout_dir = \"o\"\noptions = [\"--out-dir\", \"x\"]\n", "--out-dir is not an option here"),
            ("[[recording]]\nscene = \"a\"\nout_dir = \"o\"\ncolour = 1\n", "unknown field"),
            ("options = []\n", "no [[recording]]"),
        ] {
            std::fs::write(&m, body).unwrap();
            let err = read_manifest(&m, &[]).unwrap_err().to_string();
            assert!(err.contains("m.toml") && err.contains(says), "{err}");
        }
        // The same entries as CSV, columns in another order, shared options from the command line.
        let c = dir.join("m.csv");
        std::fs::write(&c, "out_dir,name,scene,calib,detections,videos,options\nout/a,,a,,,,\nout/b, b ,,b/Calib.toml,b/pose,,--fps   30\nout/c,,,c/Calib.toml,,c/videos,\n").unwrap();
        let shared = ["--export".to_string(), "json,csv".to_string()];
        assert_eq!(read_manifest(&c, &shared).unwrap(), e);
        for (body, says) in [
            ("out_dir,scene\n", "no rows after the header"),
            ("name,scene\nx,a\n", "row 2 (recording 0): no out_dir"),
            ("out_dir,scene,colour\no,a,red\n", "unknown field"),
            ("out_dir,scene\no,a,extra\n", "invalid manifest"),
        ] {
            std::fs::write(&c, body).unwrap();
            let err = read_manifest(&c, &[]).unwrap_err().to_string();
            assert!(err.contains("m.csv") && err.contains(says), "{err}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
