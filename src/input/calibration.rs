//! Calibration files, the format detected from the file name: the VoxelPose JSON layout
//! (Campus, Shelf; millimetres), Anipose / Pose2Sim `Calib.toml`, Qualisys `.qca.txt`
//! (millimetres, 1/64-pixel intrinsics), EasyMocap's `intri.yml` + `extri.yml` and CMU
//! Panoptic's JSON (centimetres; a folder of `camera*_calibration.json` or the sequence's
//! `calibration_<seq>.json`).
//!
//! Units: VoxelPose and Qualisys fix millimetres. Calib.toml and the yml files are in whatever
//! unit the calibration board was measured in: Pose2Sim writes metres, Anipose the board's unit
//! (often millimetres). These are read as metres unless the cameras' median distance from the
//! world origin exceeds `MM_IF_FARTHER` (no motion-capture rig stands 50 m away; a 50 mm rig
//! does not exist either), in which case they are millimetres, converted, and said so.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use std::path::Path;

/// Median camera distance from the origin above which a unitless calibration is millimetres.
const MM_IF_FARTHER: f64 = 50.0;

/// Read cameras from `path`; `image_size` is used where the format does not hold it.
pub fn read(path: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Camera>> {
    let cameras = read_format(path, image_size)?;
    // EasyMocap's pair: the intrinsics are in one file, the pose in the other.
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let source = if name == "intri.yml" || name == "extri.yml" { format!("{} (intrinsics) and extri.yml (rotation, translation)", path.with_file_name("intri.yml").display()) } else { path.display().to_string() };
    for (i, c) in cameras.iter().enumerate() {
        if cameras[..i].iter().any(|o| o.name == c.name) {
            return Err(Error::input(&source, format!("two cameras are named {:?}: camera folders are matched to cameras by name, so each needs its own", c.name)));
        }
        if let Some(problem) = c.problem() {
            return Err(Error::input(&source, format!("camera {}: {problem}", c.name)));
        }
    }
    Ok(cameras)
}

fn read_format(path: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Camera>> {
    if let Err(e) = std::fs::metadata(path) {
        return Err(Error::io(path, e));
    }
    if path.is_dir() {
        return super::panoptic::read(&super::panoptic::files_in(path)?);
    }
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name.ends_with(".qca.txt") {
        return super::qualisys::read(path);
    }
    if name == "intri.yml" || name == "extri.yml" {
        return super::opencv_yml::read(path).map(|c| to_metres(path, c));
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") if super::panoptic::is_panoptic(&super::read_json(path)?) => super::panoptic::read(&[path.to_path_buf()]),
        Some("json") => super::voxelpose::read(path, image_size),
        Some("toml") => super::calib_toml::read(path).map(|c| to_metres(path, c)),
        _ => Err(Error::input(path.display(), "unknown calibration format (supported: VoxelPose .json, Anipose/Pose2Sim .toml, Qualisys .qca.txt, EasyMocap intri.yml / extri.yml, CMU Panoptic .json or a folder of them)")),
    }
}

/// A unitless calibration in metres: converted from millimetres when its cameras stand
/// farther than `MM_IF_FARTHER` from the origin (module doc).
fn to_metres(path: &Path, mut cameras: Vec<Camera>) -> Vec<Camera> {
    let mut far: Vec<f64> = cameras.iter().map(|c| c.centre().length()).filter(|d| d.is_finite()).collect();
    far.sort_by(f64::total_cmp);
    let Some(&median) = far.get(far.len() / 2) else { return cameras };
    if median > MM_IF_FARTHER {
        log::info!("{}: cameras {median:.0} units from the origin (median): read as millimetres", path.display());
        for c in &mut cameras {
            c.translation = c.translation.map(|t| t / 1000.0);
        }
    }
    cameras
}
