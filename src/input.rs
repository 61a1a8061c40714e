//! What a user points posefuse at, and how it becomes a `Scene`: the built-in synthetic
//! scene, a folder (a scene folder as `posefuse synth` writes it, or a Shelf-style folder of
//! BODY_25 peaks with a VoxelPose calibration), or a keypoint folder with its calibration.

use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::synth::SynthConfig;
use crate::io::outputs::InputPaths;
use std::path::{Path, PathBuf};

/// A keypoint recording: calibration, keypoint folder, and how to render its evidence.
#[derive(Clone, Debug)]
pub struct Keypoints {
    pub calib: PathBuf,
    pub detections: PathBuf,
    /// OpenPose's heat-map PNGs of the same run, used instead of Gaussians at the keypoints.
    pub heatmaps: Option<PathBuf>,
    /// Those maps as they are, instead of their modes drawn at the keypoints' width
    /// (`io::openpose_heatmaps`).
    pub raw_heatmaps: bool,
    /// Frames per second; `None`: from the recording's metadata, else 25 (with a notice).
    pub fps: Option<f32>,
    /// Image pixels per heat-map cell, and the Gaussian radius of a rendered keypoint.
    pub map_scale: f32,
    pub peak_sigma_px: f32,
}

#[derive(Clone, Debug)]
pub enum Input {
    Synthetic(SynthConfig),
    Folder(PathBuf),
    Keypoints(Keypoints),
}

/// The frame rate of a keypoint folder: `given`, else the recording's metadata
/// (`io::frame_rate`), else 25 with a notice.
pub fn keypoint_fps(given: Option<f32>, detections: &Path) -> Result<f32> {
    if let Some(fps) = given {
        if !(fps.is_finite() && fps > 0.0 && fps < 10_000.0) {
            return Err(Error::Config(format!("--fps must be a positive number of frames per second below 10000, got {fps}")));
        }
        return Ok(fps);
    }
    Ok(match crate::io::frame_rate::detect(detections)? {
        Some((fps, from)) => {
            log::info!("{fps} fps, from {}", from.display());
            fps
        }
        None => {
            log::info!("no frame rate found next to {}; assuming 25 fps (pass --fps)", detections.display());
            25.0
        }
    })
}

impl Input {
    /// What the input reads, which no output may overwrite (`io::outputs`).
    pub fn paths(&self) -> InputPaths {
        match self {
            Input::Synthetic(_) => InputPaths::default(),
            // A scene folder is read by name: its files are protected, but a result may be
            // written beside them (and rewritten: what posefuse wrote there is its own).
            Input::Folder(dir) => {
                let ours = crate::io::outputs::written_by_posefuse(dir);
                let mut files = Vec::new();
                let mut stack = vec![dir.clone()];
                while let Some(d) = stack.pop() {
                    for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                        match e.file_type() {
                            Ok(t) if t.is_dir() && d == *dir => stack.push(e.path()),
                            Ok(t) if t.is_file() && !(d == *dir && ours.contains(&e.file_name().to_string_lossy().into_owned())) => files.push(e.path()),
                            _ => {}
                        }
                    }
                }
                InputPaths { files, folders: Vec::new() }
            }
            Input::Keypoints(k) => {
                // A calibration folder (Panoptic's one file per camera) is read by listing it.
                let calib_dir = k.calib.is_dir().then(|| k.calib.clone());
                let mut files: Vec<PathBuf> = calib_dir.is_none().then(|| k.calib.clone()).into_iter().collect();
                // EasyMocap's calibration is a pair of files.
                if k.calib.file_name().is_some_and(|n| n == "intri.yml" || n == "extri.yml") {
                    files.extend(["intri.yml", "extri.yml"].map(|n| k.calib.with_file_name(n)));
                }
                InputPaths { files, folders: [Some(k.detections.clone()), k.heatmaps.clone(), calib_dir].into_iter().flatten().collect() }
            }
        }
    }
}

/// The scene of `input`, restricted to the absolute frames `frames` (inclusive) when given.
pub fn open(input: &Input, frames: Option<(usize, usize)>) -> Result<Scene> {
    let scene = match input {
        Input::Synthetic(cfg) => {
            cfg.check()?;
            crate::synth::generate(cfg)
        }
        Input::Folder(dir) if dir.join("shelf_detections_body25.json.gz").exists() => crate::datasets::shelf(dir, None, None)?,
        Input::Folder(dir) => crate::io::scene_dir::read(dir)?,
        Input::Keypoints(k) => {
            let fps = keypoint_fps(k.fps, &k.detections)?;
            crate::datasets::keypoint_scene_with_heatmaps(&k.calib, &k.detections, k.heatmaps.as_deref().map(|h| (h, k.raw_heatmaps)), fps, k.map_scale, k.peak_sigma_px, frames)?
        }
    };
    match frames {
        Some((first, last)) => scene.select_frames(first, last),
        None => Ok(scene),
    }
}
