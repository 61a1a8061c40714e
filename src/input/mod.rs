//! What a user points posefuse at, and how it becomes a `Scene`: the built-in synthetic
//! scene, a folder (a scene folder as `posefuse synth` writes it, or a Shelf-style folder of
//! BODY_25 peaks with a VoxelPose calibration), or a keypoint folder with its calibration.

pub mod assemble;
pub mod bench_instance;
pub mod body25_peaks;
pub mod calib_toml;
pub mod calibration;
pub mod datasets;
pub mod names;
pub mod frame_rate;
pub mod opencv_yml;
pub mod openpose_heatmaps;
pub mod openpose_json;
pub mod panoptic;
pub mod qualisys;
pub mod scene;
pub mod scene_dir;
pub mod synth;
pub mod videos;
pub mod voxelpose;

use crate::error::{Error, Result};
use crate::input::scene::Scene;
use crate::input::synth::SynthConfig;
use crate::output::outputs::InputPaths;
pub(crate) use names::last_number;
use std::path::{Path, PathBuf};

/// A keypoint recording: calibration, keypoint folder, and how to render its evidence.
#[derive(Clone, Debug)]
pub struct Keypoints {
    pub calib: PathBuf,
    pub detections: PathBuf,
    /// OpenPose's heat-map PNGs of the same run, used instead of Gaussians at the keypoints.
    pub heatmaps: Option<PathBuf>,
    /// Those maps as they are, instead of their modes drawn at the keypoints' width
    /// (`input::openpose_heatmaps`).
    pub raw_heatmaps: bool,
    /// The files' part candidates (every peak of the network's maps) as the data term's
    /// evidence instead of the keypoints (`datasets::Maps::Peaks`).
    pub part_candidates: bool,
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
    /// One video (or image folder) per camera, through the 2D network (`detect`).
    Videos(crate::input::videos::Videos),
}

impl Keypoints {
    /// What the data term draws.
    pub fn maps(&self) -> crate::input::datasets::Maps {
        use crate::input::datasets::Maps;
        match (&self.heatmaps, self.part_candidates) {
            (Some(dir), _) => Maps::Pngs(dir.clone(), self.raw_heatmaps),
            (None, true) => Maps::Peaks,
            (None, false) => Maps::Keypoints,
        }
    }
}

/// The frame rate of a keypoint folder: `given`, else the recording's metadata
/// (`input::frame_rate`), else 25 with a notice.
pub fn keypoint_fps(given: Option<f32>, detections: &Path) -> Result<f32> {
    if let Some(fps) = given {
        if !(fps.is_finite() && fps > 0.0 && fps < 10_000.0) {
            return Err(Error::Config(format!("--fps must be a positive number of frames per second below 10000, got {fps}")));
        }
        return Ok(fps);
    }
    Ok(match crate::input::frame_rate::detect(detections)? {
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
    /// What the input reads, which no output may overwrite (`output::outputs`).
    pub fn paths(&self) -> InputPaths {
        match self {
            Input::Synthetic(_) => InputPaths::default(),
            // A scene folder is read by name (`scene_dir`): those files are protected, and a
            // result may be written beside them.
            Input::Folder(dir) => {
                let named = ["scene.json", "detections.json", "gt.json"].map(|n| dir.join(n));
                let maps = std::fs::read_dir(dir.join("heatmaps")).into_iter().flatten().flatten().map(|e| e.path());
                InputPaths { files: named.into_iter().chain(maps).collect(), folders: Vec::new() }
            }
            Input::Keypoints(k) => {
                let calib = calibration_paths(&k.calib);
                InputPaths { files: calib.files, folders: [Some(k.detections.clone()), k.heatmaps.clone()].into_iter().flatten().chain(calib.folders).collect() }
            }
            Input::Videos(v) => {
                let calib = calibration_paths(&v.calib);
                InputPaths { files: calib.files.into_iter().chain(v.detect.model.clone()).collect(), folders: std::iter::once(v.videos.clone()).chain(calib.folders).collect() }
            }
        }
    }
}

/// What a calibration reads: its file, EasyMocap's pair of files, or a folder (Panoptic's one
/// file per camera, read by listing it).
fn calibration_paths(calib: &Path) -> InputPaths {
    if calib.is_dir() {
        return InputPaths { files: Vec::new(), folders: vec![calib.to_path_buf()] };
    }
    let mut files = vec![calib.to_path_buf()];
    if calib.file_name().is_some_and(|n| n == "intri.yml" || n == "extri.yml") {
        files.extend(["intri.yml", "extri.yml"].map(|n| calib.with_file_name(n)));
    }
    InputPaths { files, folders: Vec::new() }
}

/// The scene of `input`, restricted to the absolute frames `frames` (inclusive) when given.
pub fn open(input: &Input, frames: Option<(usize, usize)>) -> Result<Scene> {
    open_with_progress(input, frames, &|_, _| {})
}

/// `open`, saying `progress(camera-frames done, of how many)` while a 2D network runs.
pub fn open_with_progress(input: &Input, frames: Option<(usize, usize)>, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<Scene> {
    let scene = match input {
        Input::Synthetic(cfg) => {
            cfg.check()?;
            crate::input::synth::generate(cfg)
        }
        Input::Folder(dir) if dir.join("shelf_detections_body25.json.gz").exists() => crate::input::datasets::shelf(dir, None, None)?,
        Input::Folder(dir) => crate::input::scene_dir::read(dir)?,
        Input::Keypoints(k) => {
            let fps = keypoint_fps(k.fps, &k.detections)?;
            crate::input::datasets::keypoint_scene_with_heatmaps(&k.calib, &k.detections, &k.maps(), fps, k.map_scale, k.peak_sigma_px, frames)?
        }
        Input::Videos(v) => crate::input::videos::scene(&crate::input::videos::Videos { detect: crate::detect::DetectOptions { frames, ..v.detect.clone() }, ..v.clone() }, progress)?,
    };
    match frames {
        Some((first, last)) => scene.select_frames(first, last),
        None => Ok(scene),
    }
}

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::input(path.display(), format!("invalid JSON: {e}")))
}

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

/// For each camera folder, the index of its camera in `cameras`: by name where every folder's
/// name, without "json" and separators, is one camera's (`front_json` -> `front`); else by the
/// numbers in the names where each folder's last number is one camera's (`cam_10_json` and
/// `camera10`: numbers compared as numbers); else by position, with a warning saying so.
pub(crate) fn match_cameras(folders: &[std::path::PathBuf], cameras: &[crate::model::camera::Camera], what: &Path) -> Vec<usize> {
    let stem = |s: &str| s.to_lowercase().replace("json", "").replace(['_', '-', '.', ' '], "");
    let names: Vec<String> = folders.iter().map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()).collect();
    let one_to_one = |key: &dyn Fn(&str) -> Option<String>| -> Option<Vec<usize>> {
        let of_cam: Vec<Option<String>> = cameras.iter().map(|c| key(&c.name)).collect();
        let picked: Option<Vec<usize>> = names.iter().map(|n| {
            let k = key(n)?;
            let mut hits = of_cam.iter().enumerate().filter(|(_, c)| c.as_ref() == Some(&k));
            let (i, _) = hits.next()?;
            hits.next().is_none().then_some(i)
        }).collect();
        picked.filter(|p| p.iter().collect::<std::collections::BTreeSet<_>>().len() == p.len())
    };
    if let Some(p) = one_to_one(&|s| Some(stem(s)).filter(|k| !k.is_empty())) {
        return p;
    }
    if let Some(p) = one_to_one(&|s| last_number(s).map(|n| n.to_string())) {
        return p;
    }
    let cams: Vec<&str> = cameras.iter().map(|c| c.name.as_str()).collect();
    log::warn!(
        "{}: camera folders {} matched to calibration cameras {} by position (their names and numbers do not match); rename the folders after the cameras to be sure",
        what.display(),
        names.join(", "),
        cams.join(", ")
    );
    (0..folders.len()).collect()
}
