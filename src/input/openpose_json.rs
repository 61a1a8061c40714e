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

use crate::model::body::NUM_JOINTS;
use crate::error::{Error, Result};
use crate::input::scene::Detection2D;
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
    /// Keypoints per person.
    pub fn parts(self) -> usize {
        match self {
            Layout::Body25 => 25,
            Layout::Coco18 => 18,
            Layout::Coco17 => 17,
            Layout::BlazePose33 => 33,
        }
    }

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
    drop_coincident_limb_keypoints(&mut joints);
    let (neck, shoulders, ears, eyes, nose) = layout.head_sources();
    let keypoints = crate::head::Keypoints { neck: neck.and_then(at), shoulders: shoulders.map(at), ears: ears.map(at), eyes: eyes.map(at), nose: at(nose) };
    let (neck, head) = crate::head::evidence(&keypoints);
    for (j, e) in [(crate::model::body::NECK, neck), (crate::model::body::HEAD_TOP, head)] {
        if let Some(e) = e {
            joints[j] = e;
        }
    }
    Detection2D { joints }
}

/// Two keypoints of one limb bone (`skeleton::BONES` of kind `Limb`) on the same pixel: the
/// lower-scored one (the outer one, the bone's `b`, on a tie) is not a detection. OpenPose
/// writes such pairs, an elbow on its shoulder, a knee on its hip (0.05% of Panoptic's limb
/// pairs on exactly one pixel, against 0.003% 0.5-3 px apart, where limbs seen end on would put
/// some 35 times as many); the copy's ray then pulls the joint onto its neighbour
/// (docs/DESIGN.md).
fn drop_coincident_limb_keypoints(joints: &mut [[f32; 3]; NUM_JOINTS]) {
    use crate::model::skeleton::{BONES, BoneKind};
    for bone in BONES.iter().filter(|b| b.kind == BoneKind::Limb) {
        let (pa, pb) = (joints[bone.a], joints[bone.b]);
        if pa[2] > 0.0 && pb[2] > 0.0 && (pa[0] - pb[0]).hypot(pa[1] - pb[1]) < 0.5 {
            joints[if pb[2] > pa[2] { bone.a } else { bone.b }] = [0.0; 3];
        }
    }
}

#[derive(Deserialize)]
struct FileJson {
    people: Vec<PersonJson>,
    /// OpenPose's `--part_candidates`: per body part (keys "0", "1", ...), every peak of its
    /// heat map as flat [x, y, score, ...].
    #[serde(default)]
    part_candidates: Option<Vec<std::collections::BTreeMap<String, Vec<f32>>>>,
}

/// One frame's people (flat [x, y, score, ...] each) and, where the file has them, its part
/// candidates (per part, (x, y, score)).
type Frame = (Vec<Vec<f32>>, Option<Vec<Vec<[f32; 3]>>>);

/// OpenPose's part candidates as lists per part, in part order.
fn part_candidates(c: Vec<std::collections::BTreeMap<String, Vec<f32>>>) -> std::result::Result<Option<Vec<Vec<[f32; 3]>>>, String> {
    let Some(parts) = c.into_iter().next() else { return Ok(None) };
    let mut out: Vec<Vec<[f32; 3]>> = Vec::new();
    for (key, flat) in parts {
        let part: usize = key.parse().map_err(|_| format!("part_candidates: key {key:?} is not a part number"))?;
        if part > 200 || flat.len() % 3 != 0 || flat.iter().any(|v| !v.is_finite()) {
            return Err(format!("part_candidates: part {key} is not a list of finite (x, y, score) triples"));
        }
        if out.len() <= part {
            out.resize(part + 1, Vec::new());
        }
        out[part] = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2].clamp(0.0, 1.0)]).collect();
    }
    Ok(Some(out))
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

/// Each person's keypoints as a flat [x, y, score, ...], from either file layout, and the part
/// candidates an OpenPose file may hold.
fn parse_frame(text: &str) -> std::result::Result<Frame, String> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("invalid JSON: {e}"))?;
    if value.is_array() {
        let instances: Vec<InstanceJson> = serde_json::from_value(value).map_err(|e| format!("invalid MMPose predictions: {e}"))?;
        let people = instances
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
            .collect::<std::result::Result<_, String>>()?;
        return Ok((people, None));
    }
    let file: FileJson = serde_json::from_value(value).map_err(|e| format!("invalid OpenPose JSON: {e}"))?;
    let candidates = file.part_candidates.map(part_candidates).transpose()?.flatten();
    Ok((file.people.into_iter().map(|p| p.pose_keypoints_2d).collect(), candidates))
}

pub struct Keypoints {
    pub camera_folders: Vec<PathBuf>,
    pub layout: Layout,
    pub first_frame: usize,
    /// `people[camera][frame]`: each person's keypoints (x, y, confidence).
    pub people: Vec<Vec<Vec<Vec<[f32; 3]>>>>,
    /// (camera, frame) pairs with no file, read as no person.
    pub missing: Vec<(usize, usize)>,
    /// `candidates[camera][frame]`: the file's part candidates, per part of `layout`, where it
    /// has them (OpenPose's `--part_candidates`, `posefuse detect`'s).
    pub candidates: Vec<Vec<Option<Vec<Vec<[f32; 3]>>>>>,
}


/// Frame numbers may run at most this many times the frames that have files (plus
/// `SPAN_SLACK`): a stray file numbered by a timestamp would otherwise make every frame from
/// the first to it a frame of the scene.
const MAX_SPAN_PER_FRAME: usize = 4;
const SPAN_SLACK: usize = 1000;

/// The keypoint files of `dir`'s camera folders, restricted to `frames` (absolute, inclusive)
/// when given, before any is read.
pub fn read_folder(dir: &Path, frames: Option<(usize, usize)>) -> Result<Keypoints> {
    let bad = |p: &Path, m: String| Error::input(p.display(), m);
    let cams = super::camera_folders(dir, |name| name.contains("json"))?;
    if cams.is_empty() {
        return Err(bad(dir, "no camera folders (sub-folders whose name contains \"json\")".into()));
    }
    // Listing first: (frame, file) per camera, so that frame numbers are checked before
    // anything is allocated for them.
    let mut listed: Vec<std::collections::BTreeMap<usize, PathBuf>> = Vec::new();
    let mut not_files = 0;
    // The frames of every file, --frames-range or not: what a range outside them is told.
    let mut extent: Option<(usize, usize)> = None;
    for cdir in &cams {
        let mut files = std::collections::BTreeMap::new();
        for e in std::fs::read_dir(cdir).map_err(|e| Error::io(cdir, e))?.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            if !name.ends_with(".json") {
                continue;
            }
            // A FIFO or socket would block the read forever; a directory cannot be read.
            if !std::fs::metadata(&p).is_ok_and(|m| m.is_file()) {
                not_files += 1;
                continue;
            }
            let f = last_number(&name).ok_or_else(|| bad(&p, "no frame number in the file name".into()))?;
            extent = Some(extent.map_or((f, f), |(lo, hi)| (lo.min(f), hi.max(f))));
            if frames.is_some_and(|(a, b)| f < a || f > b) {
                continue;
            }
            if let Some(other) = files.insert(f, p.clone()) {
                return Err(bad(cdir, format!("two files for frame {f}: {} and {}", other.display(), p.display())));
            }
        }
        listed.push(files);
    }
    if not_files > 0 {
        log::warn!("{dir}: {not_files} .json entries that are not regular files (a folder, a pipe) left out", dir = dir.display());
    }
    if let (Some((a, b)), Some((lo, hi))) = (frames, extent) {
        if a < lo || b > hi {
            return Err(bad(dir, format!("frames {a}..{b} are outside the keypoint files, which hold frames {lo}..{hi}")));
        }
    }
    check_span(dir, &listed)?;
    let mut layout = None;
    let mut per_cam: Vec<std::collections::BTreeMap<usize, (Vec<Vec<[f32; 3]>>, Option<Vec<Vec<[f32; 3]>>>)>> = Vec::new();
    for files in listed {
        let mut frames = std::collections::BTreeMap::new();
        for (f, p) in files {
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            let (found, candidates) = parse_frame(&text).map_err(|m| bad(&p, m))?;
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
            frames.insert(f, (people, candidates));
        }
        per_cam.push(frames);
    }
    let layout = layout.ok_or_else(|| bad(dir, "no person in any file: the keypoint layout cannot be recognised".into()))?;
    for (frames, cdir) in per_cam.iter().zip(&cams) {
        let parts = layout.parts();
        if let Some((f, c)) = frames.iter().find_map(|(f, (_, c))| c.as_ref().filter(|c| c.len() > parts).map(|c| (f, c))) {
            return Err(bad(cdir, format!("frame {f}: part candidates of {} parts, but the keypoints are {layout:?} ({parts} parts)", c.len())));
        }
    }
    let first = per_cam.iter().filter_map(|m| m.keys().next().copied()).min().unwrap_or(0);
    let last = per_cam.iter().filter_map(|m| m.keys().last().copied()).max().unwrap_or(0);
    let mut missing = Vec::new();
    let (mut people, mut candidates) = (Vec::new(), Vec::new());
    for (c, mut m) in per_cam.into_iter().enumerate() {
        let (p, k): (Vec<_>, Vec<_>) = (first..=last)
            .map(|f| {
                m.remove(&f).unwrap_or_else(|| {
                    missing.push((c, f));
                    (Vec::new(), None)
                })
            })
            .unzip();
        people.push(p);
        candidates.push(k);
    }
    Ok(Keypoints { camera_folders: cams, layout, first_frame: first, people, missing, candidates })
}

/// The listed frames span no more than `MAX_SPAN_PER_FRAME` times the frames with files (plus
/// `SPAN_SLACK`); otherwise the file furthest from the median frame is named.
fn check_span(dir: &Path, listed: &[std::collections::BTreeMap<usize, PathBuf>]) -> Result<()> {
    let all: std::collections::BTreeMap<usize, &PathBuf> = listed.iter().flat_map(|m| m.iter().map(|(&f, p)| (f, p))).collect();
    let (Some((&first, _)), Some((&last, _))) = (all.first_key_value(), all.last_key_value()) else {
        return Err(Error::input(dir.display(), "no keypoint files (<name><frame number>.json) in the camera folders, or none in --frames-range".to_string()));
    };
    if last - first < MAX_SPAN_PER_FRAME * all.len() + SPAN_SLACK {
        return Ok(());
    }
    let median = *all.keys().nth(all.len() / 2).unwrap();
    let (&far, path) = if median - first > last - median { all.first_key_value().unwrap() } else { all.last_key_value().unwrap() };
    Err(Error::input(
        path.display(),
        format!(
            "frame {far} is far from the other files' frames (median {median}; {} frames with files between {first} and {last}): remove the file or choose the frames with --frames-range",
            all.len()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::Layout;
    use crate::model::body::{R_ELBOW, R_KNEE, R_SHOULDER, R_WRIST};

    /// A BODY_25 person with every part at its own pixel, score 0.8.
    fn body25() -> Vec<[f32; 3]> {
        (0..25).map(|i| [100.0 + 10.0 * i as f32, 200.0 + 7.0 * i as f32, 0.8]).collect()
    }

    #[test]
    fn a_limb_keypoint_on_its_neighbours_pixel_is_dropped() {
        let kept = super::to_detection(Layout::Body25, &body25(), 0.1);
        assert!([R_SHOULDER, R_ELBOW, R_WRIST, R_KNEE].iter().all(|&j| kept.joints[j][2] == 0.8));
        // The elbow (score 0.6) on the shoulder's pixel (0.8): the elbow goes, the shoulder stays.
        let mut kp = body25();
        kp[3] = [kp[2][0], kp[2][1], 0.6];
        let d = super::to_detection(Layout::Body25, &kp, 0.1);
        assert_eq!(d.joints[R_ELBOW][2], 0.0);
        assert_eq!(d.joints[R_SHOULDER], kp[2]);
        assert_eq!(d.joints[R_WRIST], kp[4]);
        // The lower-scored one goes whichever end it is: the wrist on the elbow's pixel, scoring more.
        let mut kp = body25();
        kp[4] = [kp[3][0], kp[3][1], 0.9];
        let d = super::to_detection(Layout::Body25, &kp, 0.1);
        assert_eq!((d.joints[R_ELBOW][2], d.joints[R_WRIST]), (0.0, kp[4]));
        // A pixel apart is a limb seen nearly end on, and both stay.
        let mut kp = body25();
        kp[3] = [kp[2][0] + 1.0, kp[2][1], 0.6];
        let d = super::to_detection(Layout::Body25, &kp, 0.1);
        assert_eq!((d.joints[R_ELBOW], d.joints[R_SHOULDER]), (kp[3], kp[2]));
    }

    #[test]
    fn part_candidates_are_read_per_part_and_checked() {
        let file = r#"{"people": [], "part_candidates": [{"0": [1.5, 2.5, 0.9, 3, 4, 0.2], "2": [], "10": [5, 6, 1.5]}]}"#;
        let (people, parts) = super::parse_frame(file).unwrap();
        let parts = parts.expect("candidates");
        assert!(people.is_empty());
        // Parts in number order ("10" after "2"), missing ones empty, scores clamped to 1.
        assert_eq!(parts.len(), 11);
        assert_eq!(parts[0], vec![[1.5, 2.5, 0.9], [3.0, 4.0, 0.2]]);
        assert!(parts[1].is_empty() && parts[2].is_empty());
        assert_eq!(parts[10], vec![[5.0, 6.0, 1.0]]);
        assert!(super::parse_frame(r#"{"people": []}"#).unwrap().1.is_none());
        for bad in [r#"{"0": [1, 2]}"#, r#"{"x": [1, 2, 3]}"#, r#"{"999": [1, 2, 3]}"#] {
            let err = super::parse_frame(&format!(r#"{{"people": [], "part_candidates": [{bad}]}}"#)).unwrap_err();
            assert!(err.starts_with("part_candidates:"), "{bad}: {err}");
        }
    }
}
