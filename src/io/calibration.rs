//! Calibration files, the format detected from the file name: the VoxelPose JSON layout
//! (Campus, Shelf; millimetres), Anipose / Pose2Sim `Calib.toml` (metres), Qualisys
//! `.qca.txt` (millimetres, 1/64-pixel intrinsics) and EasyMocap's `intri.yml` + `extri.yml`
//! (metres). Each format fixes its unit; none is guessed.

use crate::camera::Camera;
use crate::error::{Error, Result};
use std::path::Path;

/// Read cameras from `path`; `image_size` is used where the format does not hold it.
pub fn read(path: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Camera>> {
    let cameras = read_format(path, image_size)?;
    for c in &cameras {
        if let Some(problem) = c.problem() {
            return Err(Error::input(path.display(), format!("camera {}: {problem}", c.name)));
        }
    }
    Ok(cameras)
}

fn read_format(path: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Camera>> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name.ends_with(".qca.txt") {
        return super::qualisys::read(path);
    }
    if name == "intri.yml" || name == "extri.yml" {
        return super::opencv_yml::read(path);
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => super::voxelpose::read(path, image_size),
        Some("toml") => super::calib_toml::read(path),
        _ => Err(Error::input(path.display(), "unknown calibration format (supported: VoxelPose .json, Anipose/Pose2Sim .toml, Qualisys .qca.txt, EasyMocap intri.yml / extri.yml)")),
    }
}
