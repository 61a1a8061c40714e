//! The evaluation datasets in `shared/datasets`: Shelf (real OpenPose BODY_25 detections) and
//! Campus (real rig and ground truth, simulated 2D evidence).

use crate::input::assemble::{AssemblyConfig, BODY25_TO_14, assemble, head_centre, to_detection};
use crate::model::body::NUM_JOINTS;
use crate::model::camera::Camera;
use crate::error::{Error, Result};
use crate::model::heatmap::MapLayout;
use crate::input::body25_peaks;
use crate::input::scene::{Evidence, GroundTruth, Peaks, Scene};
use std::path::Path;

/// Image pixels per heat-map cell, and the Gaussian radius of a rendered peak, for keypoint
/// inputs of about 1000 px wide images.
const KEYPOINT_MAP_SCALE: f32 = 4.0;
const KEYPOINT_SIGMA_PX: f32 = 8.0;

/// A scene from BODY_25 peaks and cameras: 2D people assembled from part affinities, heat maps
/// rendered (on demand) from every peak of each joint type, and a top-of-head peak per person.
pub fn body25_scene(name: &str, cameras: Vec<Camera>, peaks: &body25_peaks::Body25Peaks, source: &Path) -> Result<Scene> {
    if peaks.views.len() != cameras.len() {
        return Err(Error::input(source.display(), format!("detections for {} cameras, the calibration has {}", peaks.views.len(), cameras.len())));
    }
    let frames = peaks.views[0].len();
    let cfg = AssemblyConfig::default();
    let mut detections = vec![Vec::with_capacity(frames); cameras.len()];
    let mut per_frame = Vec::with_capacity(frames);
    for f in 0..frames {
        let mut cams = Vec::with_capacity(cameras.len());
        for (c, view) in peaks.views.iter().enumerate() {
            let fr = &view[f];
            let people = assemble(fr, &peaks.paf_pairs, &cfg);
            let mut lists: Vec<Vec<[f32; 3]>> = BODY25_TO_14.iter().map(|&t| fr.joints[t].clone()).collect();
            lists.push(people.iter().filter_map(|p| head_centre(fr, p)).collect());
            debug_assert_eq!(lists.len(), NUM_JOINTS);
            detections[c].push(people.iter().map(|p| to_detection(fr, p)).collect());
            cams.push(lists);
        }
        per_frame.push(cams);
    }
    let layouts = cameras.iter().map(|c| MapLayout::for_image(c.width, c.height, KEYPOINT_MAP_SCALE)).collect();
    let scene = Scene {
        name: name.to_string(),
        cameras,
        fps: 25.0,
        first_frame: peaks.first_frame,
        frames,
        layouts,
        evidence: Evidence::Keypoints(Peaks { sigma_px: KEYPOINT_SIGMA_PX, peaks: per_frame }),
        detections,
        gt: None,
    };
    scene.validate(&source.display().to_string())?;
    Ok(scene)
}

/// Shelf from `dir` (`calibration_shelf.json`, `shelf_detections_body25.json.gz`, and the
/// ground truth `gt`, default `shelf_gt3d_dev.json`); `calib` replaces the calibration.
pub fn shelf(dir: &Path, calib: Option<&Path>, gt: Option<&Path>) -> Result<Scene> {
    let calib_path = calib.map(Path::to_path_buf).unwrap_or_else(|| dir.join("calibration_shelf.json"));
    let cameras = crate::input::calibration::read(&calib_path, Some((1032, 776)))?;
    let det_path = dir.join("shelf_detections_body25.json.gz");
    let peaks = body25_peaks::read(&det_path)?;
    let mut scene = body25_scene("Shelf", cameras, &peaks, &det_path)?;
    let gt_path = gt.map(Path::to_path_buf).unwrap_or_else(|| dir.join("shelf_gt3d_dev.json"));
    if gt_path.exists() || gt.is_some() {
        let g: GroundTruth = crate::input::read_json(&gt_path)?;
        check_gt(&g, &gt_path)?;
        scene.gt = Some(g);
    }
    Ok(scene)
}

fn check_gt(g: &GroundTruth, path: &Path) -> Result<()> {
    for f in &g.frames {
        for a in &f.actors {
            if a.joints_m.iter().flatten().any(|v| !v.is_finite()) {
                return Err(Error::input(path.display(), format!("frame {}, actor {}: a joint is not finite", f.frame, a.id)));
            }
        }
    }
    Ok(())
}


/// Campus's real rig and ground truth with simulated 2D evidence: no real Campus detections
/// are available, so the synthetic detector model (`synth::simulate_detector`) is run on the
/// ground-truth poses in Campus's cameras (360 x 288 px). Scores on it measure the method on a
/// real rig and real motion, and are not comparable with published Campus numbers.
pub fn campus_simulated(dir: &Path, calib: Option<&Path>, gt: Option<&Path>, seed: u64) -> Result<Scene> {
    let calib_path = calib.map(Path::to_path_buf).unwrap_or_else(|| dir.join("calibration_campus.json"));
    let cameras = crate::input::calibration::read(&calib_path, Some((360, 288)))?;
    let gt_path = gt.map(Path::to_path_buf).unwrap_or_else(|| dir.join("campus_gt3d_eval.json"));
    let g: GroundTruth = crate::input::read_json(&gt_path)?;
    check_gt(&g, &gt_path)?;
    let (first, last) = match (g.frames.iter().map(|f| f.frame).min(), g.frames.iter().map(|f| f.frame).max()) {
        (Some(a), Some(b)) => (a, b),
        _ => return Err(Error::input(gt_path.display(), "no frames")),
    };
    let n = last - first + 1;
    let mut poses = vec![Vec::new(); n];
    for f in &g.frames {
        poses[f.frame - first] = f.actors.iter().map(|a| a.joints_m.map(glam::DVec3::from)).collect();
    }
    // Campus images are 360 px wide: noise and peak size scaled down from the 640 px default.
    let cfg = crate::input::synth::SynthConfig { seed, noise_px: 2.0, peak_sigma_px: 4.0, map_scale: 2.0, ..Default::default() };
    let keys: Vec<usize> = (first..=last).collect();
    let (peaks, detections) = crate::input::synth::simulate_detector(&cameras, &crate::input::synth::detected(&poses), &keys, &cfg);
    let layouts = cameras.iter().map(|c| MapLayout::for_image(c.width, c.height, cfg.map_scale)).collect();
    let scene = Scene {
        name: "Campus (real rig and ground truth, SIMULATED 2D evidence)".into(),
        cameras,
        fps: 25.0,
        first_frame: first,
        frames: n,
        layouts,
        evidence: Evidence::Keypoints(Peaks { sigma_px: cfg.peak_sigma_px, peaks }),
        detections,
        gt: Some(g),
    };
    scene.validate(&dir.display().to_string())?;
    Ok(scene)
}

/// Image pixels per heat-map cell and peak radius for keypoint folders of HD video.
pub const VIDEO_MAP_SCALE: f32 = 8.0;
pub const VIDEO_SIGMA_PX: f32 = 12.0;

/// What a keypoint recording's data term draws.
#[derive(Clone, Debug)]
pub enum Maps {
    /// Each person's keypoints as Gaussians of `sigma_px`.
    Keypoints,
    /// The keypoint files' part candidates (every peak of the network's maps: OpenPose's
    /// `--part_candidates`, `posefuse detect`'s) near a person of the frame, as Gaussians of
    /// `sigma_px` with the peak's height; the neck and top_head (no part of every network) as
    /// `Keypoints` draws them.
    Peaks,
    /// OpenPose's heat-map PNGs of this folder (`input/openpose_heatmaps.rs`); with `true` the
    /// maps as they are, else their modes.
    Pngs(std::path::PathBuf, bool),
}

/// A scene from an OpenPose JSON folder (any of its layouts) and a calibration: the 2D people
/// are the file's people mapped to the 14-joint model, and each joint's heat map holds every
/// person's keypoint of that joint.
pub fn keypoint_scene(calib: &Path, detections: &Path, fps: f32, map_scale: f32, sigma_px: f32) -> Result<Scene> {
    keypoint_scene_with_heatmaps(calib, detections, &Maps::Keypoints, fps, map_scale, sigma_px, None)
}

/// `keypoint_scene`, with the data term drawn from `maps`, on the absolute frames `frames`
/// (inclusive) when given: files outside them are not read.
pub fn keypoint_scene_with_heatmaps(calib: &Path, detections: &Path, maps: &Maps, fps: f32, map_scale: f32, sigma_px: f32, frames: Option<(usize, usize)>) -> Result<Scene> {
    let cameras = crate::input::calibration::read(calib, None)?;
    let kp = crate::input::openpose_json::read_folder(detections, frames)?;
    if kp.people.len() != cameras.len() {
        return Err(Error::input(
            detections.display(),
            format!("{} camera folders, but {} has {} cameras", kp.people.len(), calib.display(), cameras.len()),
        ));
    }
    // Camera c of the scene is camera folder c.
    let cameras: Vec<crate::model::camera::Camera> = crate::input::match_cameras(&kp.camera_folders, &cameras, detections).into_iter().map(|i| cameras[i].clone()).collect();
    scene_of_keypoints(cameras, kp, detections, maps, fps, map_scale, sigma_px)
}

/// The scene of keypoints `kp` seen by `cameras` (camera c sees `kp`'s camera c); `origin`
/// names where they came from in messages and the scene's name.
pub fn scene_of_keypoints(
    cameras: Vec<crate::model::camera::Camera>,
    kp: crate::input::openpose_json::Keypoints,
    origin: &Path,
    maps: &Maps,
    fps: f32,
    map_scale: f32,
    sigma_px: f32,
) -> Result<Scene> {
    let detections = origin;
    let frames = kp.people[0].len();
    let mut detections_out = vec![Vec::with_capacity(frames); cameras.len()];
    let mut peaks = vec![vec![vec![Vec::new(); NUM_JOINTS]; cameras.len()]; frames];
    for (c, per_cam) in kp.people.iter().enumerate() {
        // Keypoints far outside the image say the calibration's image size (or the folder's
        // camera) is not this camera's.
        let (w, h) = (cameras[c].width as f32, cameras[c].height as f32);
        let outside = per_cam.iter().flatten().flatten().filter(|k| k[2] > 0.0 && (k[0] < -0.5 * w || k[0] > 1.5 * w || k[1] < -0.5 * h || k[1] > 1.5 * h)).count();
        if outside > 0 {
            log::warn!(
                "{}: {outside} keypoints lie far outside camera {}'s {w} x {h} image: is the calibration's image size this camera's?",
                kp.camera_folders[c].display(),
                cameras[c].name
            );
        }
        for (f, people) in per_cam.iter().enumerate() {
            let mut dets = Vec::new();
            for person in people {
                let d = crate::input::openpose_json::to_detection(kp.layout, person, crate::evidence::MIN_EVIDENCE_SCORE);
                if d.joints.iter().filter(|j| j[2] > 0.0).count() < 4 {
                    continue;
                }
                for (j, k) in d.joints.iter().enumerate() {
                    if k[2] > 0.0 {
                        peaks[f][c][j].push(*k);
                    }
                }
                dets.push(d);
            }
            detections_out[c].push(dets);
        }
    }
    if !((1.0..=1000.0).contains(&map_scale) && sigma_px > 0.0 && sigma_px <= 1000.0) {
        return Err(Error::Config(format!("--map-scale must be from 1 to 1000 pixels per cell and --peak-sigma above 0 and at most 1000 pixels, got {map_scale} and {sigma_px}")));
    }
    let layouts = cameras.iter().map(|c| MapLayout::for_image(c.width, c.height, map_scale)).collect();
    if let Maps::Peaks = maps {
        use_part_candidates(&kp, origin, &mut peaks)?;
    }
    let (layouts, evidence) = match maps {
        Maps::Pngs(dir, raw) => {
            let heads = (0..frames).map(|f| peaks[f].iter().map(|joints| joints[crate::model::body::HEAD_TOP].clone()).collect()).collect();
            let people = (0..frames).map(|f| kp.people.iter().map(|per_cam| per_cam[f].clone()).collect()).collect();
            let pngs = crate::input::openpose_heatmaps::scan(dir, &cameras, kp.layout, kp.first_frame, crate::input::openpose_heatmaps::People { heads, keypoints: people }, sigma_px, !*raw)?;
            (pngs.layouts.clone(), Evidence::Files(std::sync::Arc::new(pngs)))
        }
        Maps::Keypoints | Maps::Peaks => (layouts, Evidence::Keypoints(Peaks { sigma_px, peaks })),
    };
    let scene = Scene {
        name: format!("{} ({:?} keypoints, {} cameras)", detections.display(), kp.layout, cameras.len()),
        cameras,
        fps,
        first_frame: kp.first_frame,
        frames,
        layouts,
        evidence,
        detections: detections_out,
        gt: None,
    };
    scene.validate(&detections.display().to_string())?;
    if !kp.missing.is_empty() {
        log::warn!("{} (camera, frame) files missing in {}, read as no person seen", kp.missing.len(), detections.display());
    }
    Ok(scene)
}

/// `peaks[frame][camera][joint]` of the limb joints from `kp`'s part candidates near a person
/// of the frame (`openpose_heatmaps::near_a_person`: a bystander the detector did not group is
/// not evidence), where the frame's file has candidates; the others keep their keypoints.
fn use_part_candidates(kp: &crate::input::openpose_json::Keypoints, origin: &Path, peaks: &mut [Vec<Vec<Vec<[f32; 3]>>>]) -> Result<()> {
    let limbs = kp.layout.limb_sources();
    let mut without = 0;
    for (c, per_frame) in kp.candidates.iter().enumerate() {
        for (f, candidates) in per_frame.iter().enumerate() {
            let Some(parts) = candidates else {
                without += 1;
                continue;
            };
            let people = &kp.people[c][f];
            for (j, &part) in limbs.iter().enumerate() {
                let near = parts.get(part).map_or(&[][..], |v| v.as_slice());
                peaks[f][c][j] = near.iter().filter(|p| crate::input::openpose_heatmaps::near_a_person(people, p)).copied().collect();
            }
        }
    }
    let all = kp.candidates.iter().map(Vec::len).sum::<usize>();
    if without == all {
        return Err(Error::input(origin.display(), "no part candidates in the keypoint files (OpenPose writes them with --part_candidates, posefuse detect always): leave out --evidence peaks"));
    }
    if without > 0 {
        log::warn!("{}: {without} of {all} (camera, frame) files hold no part candidates: their keypoints are drawn instead", origin.display());
    }
    Ok(())
}
