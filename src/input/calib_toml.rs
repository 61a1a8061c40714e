//! Anipose / Pose2Sim `Calib.toml`: one table per camera with `name`, `size` [width, height],
//! `matrix` (K, px), `distortions` [k1, k2, p1, p2] (k3 optional), `rotation` (Rodrigues
//! vector) and `translation` (metres) of world to camera, x_cam = R X + t. Tables without a
//! `matrix` (Pose2Sim's `[metadata]`) are skipped.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
struct TomlCamera {
    name: Option<String>,
    size: [f64; 2],
    matrix: [[f64; 3]; 3],
    distortions: Vec<f64>,
    rotation: [f64; 3],
    translation: [f64; 3],
    #[serde(default)]
    fisheye: bool,
}

/// Rotation matrix of a Rodrigues vector (axis times angle, radians).
pub fn rodrigues(r: [f64; 3]) -> DMat3 {
    let v = DVec3::from(r);
    let theta = v.length();
    if theta < 1e-12 {
        return DMat3::IDENTITY;
    }
    DMat3::from_axis_angle(v / theta, theta)
}

/// The Rodrigues vector of a rotation matrix (rows).
pub fn rodrigues_of(rows: [[f64; 3]; 3]) -> [f64; 3] {
    let m = DMat3::from_cols(DVec3::from(rows[0]), DVec3::from(rows[1]), DVec3::from(rows[2])).transpose();
    let (axis, angle) = glam::DQuat::from_mat3(&m).normalize().to_axis_angle();
    (axis * angle).into()
}

/// Cameras as a `Calib.toml` (the layout `read` accepts, as Anipose and Pose2Sim write it).
pub fn to_string(cameras: &[Camera]) -> String {
    let mut s = String::new();
    for (i, c) in cameras.iter().enumerate() {
        let list = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
        s += &format!("[cam_{}]\nname = {:?}\nsize = [ {:?}, {:?}]\n", i + 1, c.name, c.width as f64, c.height as f64);
        s += &format!("matrix = [ [ {}], [ {}], [ {}]]\n", list(&[c.fx, 0.0, c.cx]), list(&[0.0, c.fy, c.cy]), list(&[0.0, 0.0, 1.0]));
        s += &format!("distortions = [ {}]\nrotation = [ {}]\ntranslation = [ {}]\nfisheye = false\n\n", list(&c.dist), list(&rodrigues_of(c.rotation)), list(&c.translation));
    }
    s
}

pub fn read(path: &Path) -> Result<Vec<Camera>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let table: toml::Table = text.parse().map_err(|e| Error::input(path.display(), format!("invalid TOML: {}", crate::error::toml_reason(&text, &e))))?;
    let mut out = Vec::new();
    for (key, value) in &table {
        if value.get("matrix").is_none() {
            continue;
        }
        let c: TomlCamera = value.clone().try_into().map_err(|e| Error::input(path.display(), format!("[{key}]: {e}")))?;
        let bad = |m: &str| Err(Error::input(path.display(), format!("[{key}]: {m}")));
        if c.fisheye {
            return bad("fisheye cameras are not supported");
        }
        if !(2..=5).contains(&c.distortions.len()) {
            return bad("distortions must hold 2 to 5 coefficients (k1, k2[, p1, p2[, k3]])");
        }
        let all = c.size.iter().chain(c.matrix.iter().flatten()).chain(&c.distortions).chain(&c.rotation).chain(&c.translation);
        if all.clone().any(|v| !v.is_finite()) {
            return bad("a value is not finite");
        }
        if !(c.size[0] >= 1.0 && c.size[1] >= 1.0) {
            return bad("size must be [width, height] in pixels");
        }
        let mut d = [0.0; 5];
        d[..c.distortions.len()].copy_from_slice(&c.distortions);
        let r = rodrigues(c.rotation);
        out.push(Camera {
            name: c.name.unwrap_or_else(|| key.clone()),
            width: c.size[0].round() as u32,
            height: c.size[1].round() as u32,
            fx: c.matrix[0][0],
            fy: c.matrix[1][1],
            cx: c.matrix[0][2],
            cy: c.matrix[1][2],
            dist: d,
            rotation: [r.row(0).into(), r.row(1).into(), r.row(2).into()],
            translation: c.translation,
        });
    }
    if out.is_empty() {
        return Err(Error::input(path.display(), "no camera tables (with a `matrix`) found"));
    }
    Ok(out)
}
