//! Readers and writers, one file per format.

pub mod bench_instance;
pub mod bvh;
pub mod calib_toml;
pub mod c3d;
pub mod calibration;
pub mod export;
pub mod frame_rate;
pub mod opencv_yml;
pub mod outputs;
pub mod panoptic;
pub mod openpose_heatmaps;
pub mod openpose_json;
pub mod poses_json;
pub mod qualisys;
pub mod scene_dir;
pub mod viewer;
pub mod voxelpose;
pub mod body25_peaks;

use crate::error::{Error, Result};
use std::path::Path;

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::input(path.display(), format!("invalid JSON: {e}")))
}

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

/// The sub-folders of `dir` whose names pass `keep`, one per camera, in camera order: sorted by
/// the last number in the name (`cam2` before `cam10`), as OpenPose and Pose2Sim lay them out.
pub(crate) fn camera_folders(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<std::path::PathBuf>> {
    let mut folders = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_dir() && keep(&name) {
            folders.push((last_number(&name).unwrap_or(usize::MAX), e.path()));
        }
    }
    folders.sort();
    Ok(folders.into_iter().map(|f| f.1).collect())
}

/// For each camera folder, the index of its camera in `cameras`: by name where every folder's
/// name, without "json" and separators, is one camera's (`front_json` -> `front`); else by the
/// numbers in the names where each folder's last number is one camera's (`cam_10_json` and
/// `camera10`: numbers compared as numbers); else by position, with a warning saying so.
pub(crate) fn match_cameras(folders: &[std::path::PathBuf], cameras: &[crate::camera::Camera], what: &Path) -> Vec<usize> {
    let stem = |s: &str| s.to_lowercase().replace("json", "").replace(['_', '-', '.', ' '], "");
    let names: Vec<String> = folders.iter().map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()).collect();
    let one_to_one = |key: &dyn Fn(&str) -> Option<String>| -> Option<Vec<usize>> {
        let of_cam: Vec<Option<String>> = cameras.iter().map(|c| key(&c.name)).collect();
        let picked: Option<Vec<usize>> = names.iter().map(|n| {
            let k = key(n)?;
            let mut hits = of_cam.iter().enumerate().filter(|(_, c)| c.as_ref() == Some(&k));
            let (i, _) = hits.next()?;
            hits.next().is_none().then_some(i)
        }).collect();
        picked.filter(|p| p.iter().collect::<std::collections::BTreeSet<_>>().len() == p.len())
    };
    if let Some(p) = one_to_one(&|s| Some(stem(s)).filter(|k| !k.is_empty())) {
        return p;
    }
    if let Some(p) = one_to_one(&|s| last_number(s).map(|n| n.to_string())) {
        return p;
    }
    let cams: Vec<&str> = cameras.iter().map(|c| c.name.as_str()).collect();
    log::warn!(
        "{}: camera folders {} matched to calibration cameras {} by position (their names and numbers do not match); rename the folders after the cameras to be sure",
        what.display(),
        names.join(", "),
        cams.join(", ")
    );
    (0..folders.len()).collect()
}

/// The last number in a name (`cam03_json` -> 3, `cam03_000000000041_keypoints.json` -> 41).
pub(crate) fn last_number(s: &str) -> Option<usize> {
    let digits: Vec<(usize, char)> = s.char_indices().filter(|(_, c)| c.is_ascii_digit()).collect();
    let &(end, _) = digits.last()?;
    let mut start = end;
    let b = s.as_bytes();
    while start > 0 && b[start - 1].is_ascii_digit() {
        start -= 1;
    }
    s[start..=end].parse().ok()
}
