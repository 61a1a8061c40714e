//! A recording's videos with their calibration (`reconstruct --videos`): the 2D network
//! (`detect`) on every camera, its people straight into the keypoint path.

use crate::detect::{DetectOptions, Plan, plan, run};
use crate::detect::video::Recording;
use crate::error::{Error, Result};
use std::path::PathBuf;

/// The people of every camera's frames as a keypoint recording (COCO-17), as `--detections`
/// reads `posefuse detect`'s folders (the same rounding: `detect::rounded`), with their maps'
/// peaks as part candidates: camera c is recording c.
pub fn keypoints(plan: &Plan, progress: &(dyn Fn(u64) + Sync)) -> Result<crate::input::openpose_json::Keypoints> {
    let mut people: Vec<Vec<Vec<Vec<[f32; 3]>>>> = vec![Vec::new(); plan.recordings.len()];
    let mut candidates = vec![Vec::new(); plan.recordings.len()];
    run(
        plan,
        &mut |_, per_camera| {
            for (c, seen) in per_camera.into_iter().enumerate() {
                let seen = crate::detect::rounded(seen);
                people[c].push(seen.people.into_iter().map(|p| p.keypoints.to_vec()).collect());
                candidates[c].push(Some(seen.candidates));
            }
            Ok(())
        },
        progress,
    )?;
    if people.first().is_none_or(|p| p.is_empty()) {
        return Err(Error::input(plan.recordings[0].path.display(), format!("no frame from frame {} on", plan.first)));
    }
    let camera_folders = plan.recordings.iter().map(|r| PathBuf::from(&r.camera)).collect();
    Ok(crate::input::openpose_json::Keypoints { camera_folders, layout: crate::input::openpose_json::Layout::Coco17, first_frame: plan.first, people, missing: Vec::new(), candidates })
}

/// A recording's videos with their calibration: what `reconstruct --videos` reads.
#[derive(Clone, Debug)]
pub struct Videos {
    pub calib: PathBuf,
    pub videos: PathBuf,
    pub detect: DetectOptions,
    /// What the data term draws: the network's heat-map peaks by default.
    pub maps: crate::input::datasets::Maps,
    /// Frames per second; `None`: the videos' own rate, else 25 (with a notice).
    pub fps: Option<f32>,
    /// Image pixels per heat-map cell, and the Gaussian radius of a rendered keypoint.
    pub map_scale: f32,
    pub peak_sigma_px: f32,
}

/// A video up to this many pixels larger or smaller than its calibration's image is that image:
/// H.264 codes 1080 rows as 1088 (whole 16-pixel macroblocks), and calibrations take either.
const CODEC_PADDING_PX: usize = 16;

/// The scene of a recording's videos: the network's people of every frame (`frames`: A..B of
/// the videos, inclusive), each video matched to its calibration camera by name.
/// `progress(camera-frames done, of how many)` as the network runs (0 of them where the videos do
/// not say their length).
pub fn scene(v: &Videos, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<crate::Scene> {
    let cameras = crate::input::calibration::read(&v.calib, None)?;
    let plan = plan(&v.videos, &v.detect)?;
    let order = match_recordings(&plan.recordings, &cameras, v)?;
    let cameras: Vec<crate::model::camera::Camera> = order.iter().map(|&i| cameras[i].clone()).collect();
    for (r, c) in plan.recordings.iter().zip(&cameras) {
        let (cw, ch) = (c.width as usize, c.height as usize);
        if r.width.abs_diff(cw) > CODEC_PADDING_PX || r.height.abs_diff(ch) > CODEC_PADDING_PX {
            return Err(Error::input(r.path.display(), format!("{}x{} pixels, but calibration camera {} is {cw}x{ch}", r.width, r.height, c.name)));
        }
    }
    let fps = match v.fps {
        Some(f) => crate::input::keypoint_fps(Some(f), &v.videos)?,
        None => frame_rate(&plan.recordings, &v.videos)?,
    };
    let started = std::time::Instant::now();
    let total = plan.last.map_or(0, |l| (l + 1 - plan.first) as u64 * plan.recordings.len() as u64);
    let kp = keypoints(&plan, &|done| progress(done, total))?;
    let done = kp.people[0].len() * kp.people.len();
    log::info!("2D network: {done} camera-frames in {:.1} s ({:.1} camera-frames/s)", started.elapsed().as_secs_f64(), done as f64 / started.elapsed().as_secs_f64());
    crate::input::datasets::scene_of_keypoints(cameras, kp, &v.videos, &v.maps, fps, v.map_scale, v.peak_sigma_px)
}

/// The videos' frame rate: the one they agree on (an image folder has none), else an error
/// naming them, as a `video_info.json` whose cameras disagree is; 25 with a notice where none
/// says.
fn frame_rate(recordings: &[Recording], dir: &std::path::Path) -> Result<f32> {
    let rates: Vec<(&str, f64)> = recordings.iter().filter_map(|r| r.fps.map(|f| (r.camera.as_str(), f))).collect();
    match crate::input::frame_rate::agreed(dir, "the videos", &rates, 0.01)? {
        Some(fps) => Ok(fps as f32),
        None => {
            log::info!("{}: no video says its frame rate; assuming 25 fps (pass --fps)", dir.display());
            Ok(25.0)
        }
    }
}

/// For each recording, its calibration camera: by name where every name matches, else (as many
/// of each) by the numbers in the names or by position, as keypoint folders are matched.
fn match_recordings(recordings: &[Recording], cameras: &[crate::model::camera::Camera], v: &Videos) -> Result<Vec<usize>> {
    let by_name: Vec<Option<usize>> = recordings.iter().map(|r| cameras.iter().position(|c| c.name == r.camera)).collect();
    if let Some(order) = by_name.iter().copied().collect::<Option<Vec<usize>>>().filter(|_| recordings.len() == cameras.len()) {
        return Ok(order);
    }
    if recordings.len() != cameras.len() {
        let missing: Vec<&str> = cameras.iter().filter(|c| !recordings.iter().any(|r| r.camera == c.name)).map(|c| c.name.as_str()).collect();
        let extra: Vec<String> = recordings.iter().filter(|r| !cameras.iter().any(|c| c.name == r.camera)).map(|r| r.path.display().to_string()).collect();
        let mut why = Vec::new();
        if !missing.is_empty() {
            why.push(format!("calibration cameras with no video: {}", missing.join(", ")));
        }
        if !extra.is_empty() {
            why.push(format!("videos of no calibration camera: {}", extra.join(", ")));
        }
        return Err(Error::input(v.videos.display(), format!("{} videos for {} calibration cameras ({})", recordings.len(), cameras.len(), why.join("; "))));
    }
    let names: Vec<PathBuf> = recordings.iter().map(|r| PathBuf::from(&r.camera)).collect();
    Ok(crate::input::match_cameras(&names, cameras, &v.videos))
}
