//! 2D keypoint folders: one sub-folder per camera whose name contains "json" (sorted by the
//! last number in the name), one JSON file per frame (the frame is the last number in the file
//! name), as OpenPose `--write_json` and Pose2Sim lay them out. Each file is either
//! - OpenPose's `{"people": [{"pose_keypoints_2d": [x, y, c, ...]}]}`, or
//! - MMPose / RTMPose's per-image predictions, a list of instances
//!   `[{"keypoints": [[x, y], ...], "keypoint_scores": [s, ...]}, ...]` (also accepted:
//!   `keypoints` as a flat `[x, y, s, ...]`, as COCO result files and HRNet write it).
//!
//! The keypoint layout is recognised from the count: 25 (BODY_25), 18 (COCO-18), 17 (COCO-17,
//! MMPose / RTMPose / HRNet) or 33 (BlazePose / MediaPipe).
//!
//! A frame missing from one camera is read as "no person seen there" (and counted in
//! `missing`), so one dropped file does not stop a long clip; a file that is there but
//! malformed is an error naming it.

use crate::body::NUM_JOINTS;
use crate::error::{Error, Result};
use crate::scene::Detection2D;
use serde::Deserialize;
use super::last_number;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Body25,
    Coco18,
    Coco17,
    BlazePose33,
}

impl Layout {
    pub fn from_count(n: usize) -> Option<Layout> {
        match n {
            25 => Some(Layout::Body25),
            18 => Some(Layout::Coco18),
            17 => Some(Layout::Coco17),
            33 => Some(Layout::BlazePose33),
            _ => None,
        }
    }

    /// Source keypoint of joints 0..11 of the 14-joint model (ankles .. wrists).
    pub fn limb_sources(self) -> [usize; 12] {
        match self {
            Layout::Body25 => [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7],
            Layout::Coco18 => [10, 9, 8, 11, 12, 13, 4, 3, 2, 5, 6, 7],
            Layout::Coco17 => [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9],
            Layout::BlazePose33 => [28, 26, 24, 23, 25, 27, 16, 14, 12, 11, 13, 15],
        }
    }

    /// (neck, if the layout has one; shoulders (right, left); ears; eyes; nose).
    pub fn head_sources(self) -> (Option<usize>, [usize; 2], [usize; 2], [usize; 2], usize) {
        match self {
            Layout::Body25 => (Some(1), [2, 5], [17, 18], [15, 16], 0),
            Layout::Coco18 => (Some(1), [2, 5], [16, 17], [14, 15], 0),
            Layout::Coco17 => (None, [6, 5], [4, 3], [2, 1], 0),
            Layout::BlazePose33 => (None, [12, 11], [8, 7], [5, 2], 0),
        }
    }
}

/// The 14-joint detection of one person's keypoints: limbs mapped directly, joints 12 and 13
/// from the neck (or the shoulders) and the face (`head::evidence`). Keypoints with confidence
/// below `min_conf` count as not detected.
pub fn to_detection(layout: Layout, kp: &[[f32; 3]], min_conf: f32) -> Detection2D {
    let at = |i: usize| (kp[i][2] >= min_conf).then_some(kp[i]);
    let mut joints = [[0.0f32; 3]; NUM_JOINTS];
    for (j, &s) in layout.limb_sources().iter().enumerate() {
        if let Some(p) = at(s) {
            joints[j] = p;
        }
    }
    let (neck, shoulders, ears, eyes, nose) = layout.head_sources();
    let keypoints = crate::head::Keypoints { neck: neck.and_then(at), shoulders: shoulders.map(at), ears: ears.map(at), eyes: eyes.map(at), nose: at(nose) };
    let (neck, head) = crate::head::evidence(&keypoints);
    for (j, e) in [(crate::body::NECK, neck), (crate::body::HEAD_TOP, head)] {
        if let Some(e) = e {
            joints[j] = e;
        }
    }
    Detection2D { joints }
}

#[derive(Deserialize)]
struct FileJson {
    people: Vec<PersonJson>,
}

#[derive(Deserialize)]
struct PersonJson {
    pose_keypoints_2d: Vec<f32>,
}

/// One MMPose instance: `keypoints` [[x, y]] with `keypoint_scores`, or flat [x, y, s, ...].
#[derive(Deserialize)]
struct InstanceJson {
    keypoints: serde_json::Value,
    keypoint_scores: Option<Vec<f32>>,
}

/// Each person's keypoints as a flat [x, y, score, ...], from either file layout.
fn parse_frame(text: &str) -> std::result::Result<Vec<Vec<f32>>, String> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("invalid JSON: {e}"))?;
    if value.is_array() {
        let instances: Vec<InstanceJson> = serde_json::from_value(value).map_err(|e| format!("invalid MMPose predictions: {e}"))?;
        return instances
            .into_iter()
            .enumerate()
            .map(|(k, inst)| match (inst.keypoints, inst.keypoint_scores) {
                (serde_json::Value::Array(points), Some(scores)) if points.first().is_some_and(|p| p.is_array()) => {
                    if points.len() != scores.len() {
                        return Err(format!("instance {k}: {} keypoints but {} keypoint_scores", points.len(), scores.len()));
                    }
                    let mut flat = Vec::with_capacity(3 * points.len());
                    for (i, (p, s)) in points.iter().zip(scores).enumerate() {
                        let xy: [f32; 2] = serde_json::from_value(p.clone()).map_err(|_| format!("instance {k}, keypoint {i}: not [x, y]"))?;
                        flat.extend([xy[0], xy[1], s]);
                    }
                    Ok(flat)
                }
                (flat, None) => serde_json::from_value(flat).map_err(|_| format!("instance {k}: keypoints is neither [[x, y], ...] with keypoint_scores nor [x, y, s, ...]")),
                _ => Err(format!("instance {k}: keypoints must be [[x, y], ...] when keypoint_scores is given")),
            })
            .collect();
    }
    let file: FileJson = serde_json::from_value(value).map_err(|e| format!("invalid OpenPose JSON: {e}"))?;
    Ok(file.people.into_iter().map(|p| p.pose_keypoints_2d).collect())
}

pub struct Keypoints {
    pub camera_folders: Vec<PathBuf>,
    pub layout: Layout,
    pub first_frame: usize,
    /// `people[camera][frame]`: each person's keypoints (x, y, confidence).
    pub people: Vec<Vec<Vec<Vec<[f32; 3]>>>>,
    /// (camera, frame) pairs with no file, read as no person.
    pub missing: Vec<(usize, usize)>,
}


pub fn read_folder(dir: &Path) -> Result<Keypoints> {
    let bad = |p: &Path, m: String| Error::input(p.display(), m);
    let cams = super::camera_folders(dir, |name| name.contains("json"))?;
    if cams.is_empty() {
        return Err(bad(dir, "no camera folders (sub-folders whose name contains \"json\")".into()));
    }
    let mut layout = None;
    let mut per_cam: Vec<std::collections::BTreeMap<usize, Vec<Vec<[f32; 3]>>>> = Vec::new();
    for cdir in &cams {
        let mut frames = std::collections::BTreeMap::new();
        for e in std::fs::read_dir(cdir).map_err(|e| Error::io(cdir, e))?.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            if !name.ends_with(".json") {
                continue;
            }
            let f = last_number(&name).ok_or_else(|| bad(&p, "no frame number in the file name".into()))?;
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let found = parse_frame(&text).map_err(|m| bad(&p, m))?;
            let mut people = Vec::new();
            for (k, v) in found.iter().enumerate() {
                let l = Layout::from_count(v.len() / 3).filter(|_| v.len() % 3 == 0).ok_or_else(|| {
                    bad(&p, format!("person {k}: {} keypoint numbers; expected 3 x 25 (BODY_25), 18 (COCO-18), 17 (COCO-17) or 33 (BlazePose)", v.len()))
                })?;
                if *layout.get_or_insert(l) != l {
                    return Err(bad(&p, format!("person {k}: keypoint layout {l:?}, but earlier files are {:?}", layout.unwrap())));
                }
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(bad(&p, format!("person {k}: a keypoint value is not finite")));
                }
                people.push(v.chunks_exact(3).map(|c| [c[0], c[1], c[2].clamp(0.0, 1.0)]).collect());
            }
            if frames.insert(f, people).is_some() {
                return Err(bad(cdir, format!("two files for frame {f}")));
            }
        }
        per_cam.push(frames);
    }
    let layout = layout.ok_or_else(|| bad(dir, "no person in any file: the keypoint layout cannot be recognised".into()))?;
    let first = per_cam.iter().filter_map(|m| m.keys().next().copied()).min().unwrap_or(0);
    let last = per_cam.iter().filter_map(|m| m.keys().last().copied()).max().unwrap_or(0);
    let mut missing = Vec::new();
    let people = per_cam
        .into_iter()
        .enumerate()
        .map(|(c, mut m)| {
            (first..=last)
                .map(|f| {
                    m.remove(&f).unwrap_or_else(|| {
                        missing.push((c, f));
                        Vec::new()
                    })
                })
                .collect()
        })
        .collect();
    Ok(Keypoints { camera_folders: cams, layout, first_frame: first, people, missing })
}
