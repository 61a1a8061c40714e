//! What a user points posefuse at, and how it becomes a `Scene`: the built-in synthetic
//! scene, a folder (a scene folder as `posefuse synth` writes it, or a Shelf-style folder of
//! BODY_25 peaks with a VoxelPose calibration), or a keypoint folder with its calibration.

use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::synth::SynthConfig;
use std::path::{Path, PathBuf};

/// A keypoint recording: calibration, keypoint folder, and how to render its evidence.
#[derive(Clone, Debug)]
pub struct Keypoints {
    pub calib: PathBuf,
    pub detections: PathBuf,
    /// OpenPose's heat-map PNGs of the same run, used instead of Gaussians at the keypoints.
    pub heatmaps: Option<PathBuf>,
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
            crate::datasets::keypoint_scene_with_heatmaps(&k.calib, &k.detections, k.heatmaps.as_deref(), fps, k.map_scale, k.peak_sigma_px)?
        }
    };
    match frames {
        Some((first, last)) => scene.select_frames(first, last),
        None => Ok(scene),
    }
}
