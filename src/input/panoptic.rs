//! CMU Panoptic calibration: per camera `name`, `type` ("hd", "vga", "kinect-color"),
//! `resolution` [w, h], `K` (3x3), `distCoef` (k1, k2, p1, p2, k3), `R` (3x3, world to camera)
//! and `t` (3x1, world to camera, centimetres): x_cam = R X + t. Either one camera per file
//! (`camera00_calibration.json`, several in a folder) or the sequence's
//! `calibration_<seq>.json` with all of them under `cameras`. Of the sequence file only the
//! HD cameras are read: the VGA panels' names (`01_01`) share numbers with the HD cameras'
//! (`00_01`), and the detections of a Panoptic sequence come from its HD videos.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Deserialize)]
struct PanopticCamera {
    name: String,
    #[serde(rename = "type", default)]
    kind: Option<String>,
    resolution: [f64; 2],
    #[serde(rename = "K")]
    k: [[f64; 3]; 3],
    #[serde(rename = "distCoef")]
    dist: Vec<f64>,
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    t: [[f64; 1]; 3],
}

#[derive(Deserialize)]
struct Sequence {
    cameras: Vec<PanopticCamera>,
}

/// Is the JSON at `path` Panoptic's layout (a camera with `K` and `distCoef`, or `cameras`)?
pub fn is_panoptic(value: &serde_json::Value) -> bool {
    value.get("cameras").is_some_and(|c| c.is_array()) || (value.get("K").is_some() && value.get("distCoef").is_some())
}

/// The `camera*_calibration.json` files of `dir`, or its one `calibration_*.json`.
pub fn files_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut per_camera = Vec::new();
    let mut sequence = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("camera") && name.ends_with("_calibration.json") {
            per_camera.push((super::last_number(&name).unwrap_or(usize::MAX), e.path()));
        } else if name.starts_with("calibration_") && name.ends_with(".json") {
            sequence.push(e.path());
        }
    }
    per_camera.sort();
    match (per_camera.is_empty(), sequence.len()) {
        (false, _) => Ok(per_camera.into_iter().map(|p| p.1).collect()),
        (true, 1) => Ok(sequence),
        (true, 0) => Err(Error::input(dir.display(), "a calibration folder must hold Panoptic's camera*_calibration.json files or one calibration_<seq>.json")),
        (true, n) => Err(Error::input(dir.display(), format!("{n} calibration_*.json files: pass the one of the sequence as --calib"))),
    }
}

/// Cameras of Panoptic calibration files, in metres, in file order (a sequence file: its HD
/// cameras in its order).
pub fn read(paths: &[PathBuf]) -> Result<Vec<Camera>> {
    let mut out = Vec::new();
    for path in paths {
        let value: serde_json::Value = super::read_json(path)?;
        let cams = if value.get("cameras").is_some() {
            let s: Sequence = serde_json::from_value(value).map_err(|e| Error::input(path.display(), format!("not Panoptic's calibration layout: {e}")))?;
            let hd: Vec<PanopticCamera> = s.cameras.into_iter().filter(|c| c.kind.as_deref() == Some("hd")).collect();
            if hd.is_empty() {
                return Err(Error::input(path.display(), "no camera of type \"hd\" in `cameras`"));
            }
            hd
        } else {
            vec![serde_json::from_value(value).map_err(|e| Error::input(path.display(), format!("not Panoptic's calibration layout: {e}")))?]
        };
        for c in cams {
            out.push(camera(path, c)?);
        }
    }
    Ok(out)
}

fn camera(path: &Path, c: PanopticCamera) -> Result<Camera> {
    let bad = |m: String| Error::input(path.display(), format!("camera {}: {m}", c.name));
    if ![2, 4, 5].contains(&c.dist.len()) {
        return Err(bad(format!("distCoef holds {} values; expected k1, k2[, p1, p2[, k3]]", c.dist.len())));
    }
    if c.k[0][1].abs() > 1e-3 * c.k[0][0].abs() {
        return Err(bad(format!("K has a skew of {} px, which the pinhole model here does not hold", c.k[0][1])));
    }
    if !(c.resolution[0] >= 1.0 && c.resolution[1] >= 1.0 && c.resolution.iter().all(|v| v.fract() == 0.0)) {
        return Err(bad(format!("resolution {:?} is not [width, height] in whole pixels", c.resolution)));
    }
    let mut dist = [0.0; 5];
    dist[..c.dist.len()].copy_from_slice(&c.dist);
    Ok(Camera {
        name: c.name.clone(),
        width: c.resolution[0] as u32,
        height: c.resolution[1] as u32,
        fx: c.k[0][0],
        fy: c.k[1][1],
        cx: c.k[0][2],
        cy: c.k[1][2],
        dist,
        rotation: c.r,
        // Centimetres to metres.
        translation: [c.t[0][0] / 100.0, c.t[1][0] / 100.0, c.t[2][0] / 100.0],
    })
}
