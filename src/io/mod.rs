//! Readers and writers, one file per format.

pub mod bench_instance;
pub mod calib_toml;
pub mod calibration;
pub mod export;
pub mod frame_rate;
pub mod opencv_yml;
pub mod openpose_heatmaps;
pub mod openpose_json;
pub mod poses_json;
pub mod qualisys;
pub mod scene_dir;
pub mod voxelpose;
pub mod body25_peaks;

use crate::error::{Error, Result};
use std::path::Path;

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::input(path.display(), format!("invalid JSON: {e}")))
}

pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    // Write to a temporary name and rename, so that an interrupted run never leaves half a file.
    let tmp = path.with_extension("tmp-posefuse");
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The last number in a name (`cam03_json` -> 3, `cam03_000000000041_keypoints.json` -> 41).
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
