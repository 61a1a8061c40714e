//! Qualisys `.qca.txt` calibration (XML), converted exactly as Pose2Sim's `calibration.py`
//! (`read_qca`, `world_to_camera_persp`) does, so that a recording calibrated in Qualisys
//! gives the same cameras whether posefuse reads the `.qca.txt` or Pose2Sim's `Calib.toml`:
//! - intrinsics are in 1/64 sub-pixel units: f = focalLength / 64, c = centerPoint / 64 minus
//!   the `fov_video` origin; the distortion coefficients are divided by 64 too (as Pose2Sim
//!   does; the Pose2Sim demo's lens is close enough to pinhole that either reading gives the
//!   same reconstruction there);
//! - image size = `fov_video` right - left + 1, bottom - top + 1; `video_resolution` ("720p")
//!   scales all of it by res / 1080, as in Pose2Sim;
//! - `transform` holds the camera's position (x, y, z, mm) and rotation r11..r33: world to
//!   camera is R = diag(1, -1, -1) [r_ij] (rows as written; the half turn about x takes
//!   Qualisys's camera axes to OpenCV's) and t = -R (x, y, z) / 1000.

use crate::model::camera::Camera;
use crate::error::{Error, Result};
use std::path::Path;

pub fn read(path: &Path) -> Result<Vec<Camera>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| Error::input(path.display(), format!("invalid XML: {e}")))?;
    let cameras = doc.descendants().find(|n| n.has_tag_name("cameras")).ok_or_else(|| Error::input(path.display(), "no <cameras> element"))?;
    let mut out = Vec::new();
    for (i, cam) in cameras.children().filter(|n| n.has_tag_name("camera")).enumerate() {
        let name = cam.attribute("serial").map_or_else(|| format!("camera {i}"), str::to_string);
        let bad = |msg: String| Error::input(path.display(), format!("camera {name}: {msg}"));
        let child = |tag: &str| cam.children().find(|n| n.has_tag_name(tag)).ok_or_else(|| bad(format!("no <{tag}> element")));
        let num = |node: roxmltree::Node, attr: &str| -> Result<f64> {
            let v = node.attribute(attr).ok_or_else(|| bad(format!("<{}> has no {attr}", node.tag_name().name())))?;
            v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(format!("{attr}=\"{v}\" is not a finite number")))
        };
        if cam.attribute("viewrotation").is_some_and(|r| r.trim() != "0") {
            return Err(bad("a view rotation other than 0 is not supported".into()));
        }
        let scale = match cam.attribute("video_resolution").filter(|r| *r != "N/A") {
            Some(r) => {
                let lines: f64 = r.trim_end_matches('p').parse().map_err(|_| bad(format!("video_resolution=\"{r}\" is not like \"1080p\"")))?;
                lines / 1080.0
            }
            None => 1.0,
        };
        let fov = child("fov_video")?;
        let (left, top) = (num(fov, "left")?, num(fov, "top")?);
        let (width, height) = ((num(fov, "right")? - left + 1.0) * scale, (num(fov, "bottom")? - top + 1.0) * scale);
        if !(width >= 1.0 && height >= 1.0) {
            return Err(bad(format!("fov_video gives an image of {width} x {height} px")));
        }
        let k = child("intrinsic")?;
        let dist = [
            num(k, "radialDistortion1")? / 64.0,
            num(k, "radialDistortion2")? / 64.0,
            num(k, "tangentalDistortion1")? / 64.0,
            num(k, "tangentalDistortion2")? / 64.0,
            0.0,
        ];
        let t = child("transform")?;
        let r: Vec<f64> = ["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"].iter().map(|a| num(t, a)).collect::<Result<_>>()?;
        // Qualisys's camera frame has y up and looks down -z; OpenCV's has y down and looks
        // down +z: a half turn about x.
        let rotation = [[r[0], r[1], r[2]], [-r[3], -r[4], -r[5]], [-r[6], -r[7], -r[8]]];
        let pos = [num(t, "x")? / 1000.0, num(t, "y")? / 1000.0, num(t, "z")? / 1000.0];
        let translation: [f64; 3] = std::array::from_fn(|i| -(0..3).map(|j| rotation[i][j] * pos[j]).sum::<f64>());
        let (fx, fy) = (num(k, "focalLengthU")? / 64.0 * scale, num(k, "focalLengthV")? / 64.0 * scale);
        let (cx, cy) = ((num(k, "centerPointU")? / 64.0 - left) * scale, (num(k, "centerPointV")? / 64.0 - top) * scale);
        out.push(Camera {
            name: name.clone(),
            width: width.round() as u32,
            height: height.round() as u32,
            fx,
            fy,
            cx,
            cy,
            dist,
            rotation,
            translation,
        });
    }
    if out.is_empty() {
        return Err(Error::input(path.display(), "no <camera> elements in <cameras>"));
    }
    Ok(out)
}
