//! The posefuse scene folder, as `posefuse synth` writes it and `reconstruct --scene` reads it:
//!
//! ```text
//! DIR/scene.json        {"format": "posefuse.scene/1", "name", "fps", "first_frame", "frames",
//!                        "cameras": [Camera in metres, OpenCV model], "map_scales": [px per cell]}
//! DIR/detections.json   {"cameras": [{"name", "frames": [[[[x, y, score] x 14] per person] per frame]}]}
//! DIR/heatmaps/<camera name>.npy   float32 [frames, 14, rows, columns], values in [0, 1]
//! DIR/gt.json           optional ground truth: {"frames": [{"frame", "actors": [{"id", "joints_m"}]}]}
//! ```

use crate::model::body::NUM_JOINTS;
use crate::model::camera::Camera;
use crate::error::{Error, Result};
use crate::model::heatmap::{HeatMaps, MapLayout};
use crate::input::scene::{Detection2D, Evidence, GroundTruth, Scene};
use serde::{Deserialize, Serialize};
use npyz::WriterBuilder;
use std::path::Path;

pub const FORMAT: &str = "posefuse.scene/1";

#[derive(Serialize, Deserialize)]
struct SceneFile {
    format: String,
    name: String,
    fps: f32,
    first_frame: usize,
    frames: usize,
    cameras: Vec<Camera>,
    map_scales: Vec<f32>,
}

#[derive(Serialize, Deserialize)]
struct DetectionsFile {
    cameras: Vec<CameraDetections>,
}

#[derive(Serialize, Deserialize)]
struct CameraDetections {
    name: String,
    frames: Vec<Vec<[[f32; 3]; NUM_JOINTS]>>,
}

/// Writes `scene` as a scene folder at `dir`, as one transaction (`output::outputs`: the
/// folder held while written, its files in place all or none).
pub fn write(dir: &Path, scene: &Scene) -> Result<()> {
    let mut out = crate::output::outputs::Outputs::new(&Default::default());
    out.own(dir)?;
    out.own(&dir.join("heatmaps"))?;
    let Some(maps) = scene.maps() else {
        return Err(Error::Config("only a scene with its heat maps in memory can be written as a scene folder (a keypoint scene would render every map)".into()));
    };
    let file = SceneFile {
        format: FORMAT.into(),
        name: scene.name.clone(),
        fps: scene.fps,
        first_frame: scene.first_frame,
        frames: scene.frames,
        cameras: scene.cameras.clone(),
        map_scales: scene.layouts.iter().map(|l| l.scale).collect(),
    };
    out.stage(&dir.join("scene.json"), serde_json::to_string_pretty(&file).unwrap().as_bytes())?;
    let dets = DetectionsFile {
        cameras: scene
            .cameras
            .iter()
            .zip(&scene.detections)
            .map(|(c, per)| CameraDetections { name: c.name.clone(), frames: per.iter().map(|ps| ps.iter().map(|d| d.joints).collect()).collect() })
            .collect(),
    };
    out.stage(&dir.join("detections.json"), serde_json::to_string(&dets).unwrap().as_bytes())?;
    for (c, cam) in scene.cameras.iter().enumerate() {
        let l = scene.layouts[c];
        let mut buf = Vec::new();
        {
            let shape = [scene.frames as u64, NUM_JOINTS as u64, l.height as u64, l.width as u64];
            let mut w = npyz::WriteOptions::<f32>::new().default_dtype().shape(&shape).writer(&mut buf).begin_nd().map_err(|e| Error::io(dir, e))?;
            for f in 0..scene.frames {
                for j in 0..NUM_JOINTS {
                    w.extend(maps.map(f, c, j).iter().copied()).map_err(|e| Error::io(dir, e))?;
                }
            }
            w.finish().map_err(|e| Error::io(dir, e))?;
        }
        out.stage(&dir.join("heatmaps").join(format!("{}.npy", cam.name)), &buf)?;
    }
    if let Some(gt) = &scene.gt {
        out.stage(&dir.join("gt.json"), serde_json::to_string(gt).unwrap().as_bytes())?;
    }
    out.commit().map(drop)
}

fn read_npy(path: &Path, frames: usize) -> Result<(MapLayout, Vec<f32>)> {
    let bad = |m: String| Error::input(path.display(), m);
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(format!("not a .npy file: {e}")))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 4 || shape[0] as usize != frames || shape[1] as usize != NUM_JOINTS {
        return Err(bad(format!("heat maps have shape {shape:?}, expected [{frames}, {NUM_JOINTS}, rows, columns]")));
    }
    if npy.dtype() != npyz::DType::Plain("<f4".parse().unwrap()) {
        return Err(bad(format!("heat maps must be little-endian float32, found {:?}", npy.dtype())));
    }
    let data: Vec<f32> = npy.into_vec().map_err(|e| bad(format!("truncated or unreadable data: {e}")))?;
    Ok((MapLayout { width: shape[3] as u32, height: shape[2] as u32, scale: 1.0 }, data))
}

pub fn read(dir: &Path) -> Result<Scene> {
    let path = dir.join("scene.json");
    let file: SceneFile = super::read_json(&path)?;
    if file.format != FORMAT {
        return Err(Error::input(path.display(), format!("format is \"{}\", expected \"{FORMAT}\"", file.format)));
    }
    if file.map_scales.len() != file.cameras.len() {
        return Err(Error::input(path.display(), format!("{} cameras but {} map scales", file.cameras.len(), file.map_scales.len())));
    }
    let det_path = dir.join("detections.json");
    let dets: DetectionsFile = super::read_json(&det_path)?;
    if dets.cameras.len() != file.cameras.len() {
        return Err(Error::input(
            det_path.display(),
            format!("detections for {} cameras, but {} has {} cameras", dets.cameras.len(), path.display(), file.cameras.len()),
        ));
    }
    let mut layouts = Vec::new();
    let mut data = Vec::new();
    for (c, cam) in file.cameras.iter().enumerate() {
        let p = dir.join("heatmaps").join(format!("{}.npy", cam.name));
        let (mut l, d) = read_npy(&p, file.frames)?;
        l.scale = file.map_scales[c];
        layouts.push(l);
        data.push(d);
    }
    let mut heat = HeatMaps::zeros(file.first_frame, file.frames, NUM_JOINTS, layouts.clone());
    for f in 0..file.frames {
        for (c, l) in layouts.iter().enumerate() {
            let n = l.cells() * NUM_JOINTS;
            let o = heat.offset(f, c, 0);
            heat.data[o..o + n].copy_from_slice(&data[c][f * n..(f + 1) * n]);
        }
    }
    let mut detections = Vec::new();
    for (c, cd) in dets.cameras.into_iter().enumerate() {
        if cd.frames.len() != file.frames {
            return Err(Error::input(det_path.display(), format!("camera {c} ({}): {} frames, expected {}", cd.name, cd.frames.len(), file.frames)));
        }
        detections.push(cd.frames.into_iter().map(|ps| ps.into_iter().map(|joints| Detection2D { joints }).collect()).collect());
    }
    let gt_path = dir.join("gt.json");
    let gt: Option<GroundTruth> = if gt_path.exists() { Some(super::read_json(&gt_path)?) } else { None };
    let scene = Scene {
        name: file.name,
        cameras: file.cameras,
        fps: file.fps,
        first_frame: file.first_frame,
        frames: file.frames,
        layouts,
        evidence: Evidence::Maps(heat),
        detections,
        gt,
    };
    scene.validate(&dir.display().to_string())?;
    Ok(scene)
}
