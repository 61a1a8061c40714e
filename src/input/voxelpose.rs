//! Calibration in the VoxelPose JSON layout (Campus, Shelf): per camera id, `R` (world to
//! camera), `T` (the camera centre in world coordinates, millimetres), `fx, fy, cx, cy`, `k`
//! (k1..k3) and `p` (p1, p2). The image size is not in the file: it is taken from the
//! `projection_matrices_*.json` beside it (`image_width`, `image_height`) or given.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Deserialize)]
struct VpCamera {
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    #[serde(rename = "T")]
    t: [[f64; 1]; 3],
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k: [[f64; 1]; 3],
    p: [[f64; 1]; 2],
}

#[derive(Deserialize)]
struct ImageSize {
    image_width: u32,
    image_height: u32,
}

/// Look for the image size in a `projection_matrices_*.json` beside `calib`.
fn sibling_size(calib: &Path) -> Option<(u32, u32)> {
    let dir = calib.parent()?;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with("projection_matrices") && name.ends_with(".json") {
            let s: ImageSize = super::read_json(&e.path()).ok()?;
            return Some((s.image_width, s.image_height));
        }
    }
    None
}

/// Cameras sorted by their numeric id, in metres.
pub fn read(path: &Path, image_size: Option<(u32, u32)>) -> Result<Vec<Camera>> {
    let cams: BTreeMap<String, VpCamera> = super::read_json(path)?;
    let size = image_size.or_else(|| sibling_size(path)).ok_or_else(|| {
        Error::input(path.display(), "the VoxelPose layout has no image size and no projection_matrices_*.json with one is beside it")
    })?;
    let mut ids: Vec<(u64, String)> = Vec::new();
    for id in cams.keys() {
        let n = id.parse::<u64>().map_err(|_| Error::input(path.display(), format!("camera id {id:?} is not a number")))?;
        ids.push((n, id.clone()));
    }
    ids.sort();
    if ids.is_empty() {
        return Err(Error::input(path.display(), "no cameras"));
    }
    let mut out = Vec::new();
    for (n, id) in ids {
        let c = &cams[&id];
        let all = c.r.iter().flatten().chain(c.t.iter().flatten()).chain([&c.fx, &c.fy, &c.cx, &c.cy]).chain(c.k.iter().flatten()).chain(c.p.iter().flatten());
        if all.clone().any(|v| !v.is_finite()) {
            return Err(Error::input(path.display(), format!("camera {id}: a value is not finite")));
        }
        let r = glam::DMat3::from_cols_array_2d(&c.r).transpose();
        if (r.determinant() - 1.0).abs() > 1e-3 {
            return Err(Error::input(path.display(), format!("camera {id}: R is not a rotation (det {:.4})", r.determinant())));
        }
        let centre_m = glam::DVec3::new(c.t[0][0], c.t[1][0], c.t[2][0]) / 1000.0;
        let t = -(r * centre_m);
        out.push(Camera {
            name: format!("cam{n}"),
            width: size.0,
            height: size.1,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            dist: [c.k[0][0], c.k[1][0], c.p[0][0], c.p[1][0], c.k[2][0]],
            rotation: c.r,
            translation: t.into(),
        });
    }
    Ok(out)
}

/// Cameras in the VoxelPose layout (ids 0.., centres in millimetres), for round trips; the
/// image size is not part of it.
pub fn to_string(cameras: &[Camera]) -> String {
    let entries: serde_json::Map<String, serde_json::Value> = cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let centre = c.centre() * 1000.0;
            let d = c.dist;
            let v = serde_json::json!({
                "R": c.rotation, "T": [[centre.x], [centre.y], [centre.z]],
                "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                "k": [[d[0]], [d[1]], [d[4]]], "p": [[d[2]], [d[3]]],
            });
            (i.to_string(), v)
        })
        .collect();
    serde_json::Value::Object(entries).to_string()
}
