//! Measures of a reconstruction that need no ground truth, as compared with Pose2Sim: bone
//! lengths over frames (median and standard deviation), jitter (median |second difference| of
//! joint positions between consecutive frames), gross outliers (the frames where a bone is
//! longer than 1.5x its median or shorter than 1/1.5 of it), and the reprojection error
//! against the 2D detections.

use crate::model::body::*;
use crate::poses::PoseFrame;
use crate::input::scene::Scene;
use glam::{DVec2, DVec3};
use serde::Serialize;
use std::collections::BTreeMap;

const BONES_REPORTED: [(&str, usize, usize); 8] = [
    ("thigh_r", R_HIP, R_KNEE),
    ("thigh_l", L_HIP, L_KNEE),
    ("shank_r", R_KNEE, R_ANKLE),
    ("shank_l", L_KNEE, L_ANKLE),
    ("upper_arm_r", R_SHOULDER, R_ELBOW),
    ("upper_arm_l", L_SHOULDER, L_ELBOW),
    ("forearm_r", R_ELBOW, R_WRIST),
    ("forearm_l", L_ELBOW, L_WRIST),
];

/// A bone leaves its usual range beyond this factor of its median, either way (the gross
/// outliers above: a limb that stretches or folds).
pub const USUAL_RANGE: f64 = 1.5;

#[derive(Clone, Debug, Serialize)]
pub struct Bone {
    pub name: &'static str,
    pub median_mm: f64,
    pub std_mm: f64,
    pub max_over_median: f64,
    /// The frames (absolute, as runs first..=last) where it is longer than `USUAL_RANGE` times
    /// its median or shorter than its median over `USUAL_RANGE`.
    pub outside_frames: Vec<(usize, usize)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Motion {
    pub person: usize,
    pub frames: usize,
    pub bones: Vec<Bone>,
    /// Median over joints and interior frames of |p[t+1] - 2 p[t] + p[t-1]|, millimetres.
    pub jitter_mm: f64,
}

/// The upper median (sorts `v`); NaN when empty.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

fn point(j: [f32; 4]) -> DVec3 {
    DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)
}

/// Bone and jitter measures of each person (frames in order; jitter over consecutive frames).
pub fn motion(poses: &[PoseFrame]) -> Vec<Motion> {
    let mut by: BTreeMap<usize, BTreeMap<usize, &PoseFrame>> = BTreeMap::new();
    for p in poses {
        by.entry(p.person).or_default().insert(p.frame, p);
    }
    by.into_iter()
        .map(|(person, frames)| {
            let bones = BONES_REPORTED
                .iter()
                .map(|&(name, a, b)| {
                    let by_frame: Vec<(usize, f64)> = frames.iter().map(|(&f, p)| (f, (point(p.joints[a]) - point(p.joints[b])).length() * 1000.0)).collect();
                    let mut len: Vec<f64> = by_frame.iter().map(|&(_, l)| l).collect();
                    let n = len.len() as f64;
                    let mean = len.iter().sum::<f64>() / n;
                    let std = (len.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
                    let max = len.iter().cloned().fold(0.0, f64::max);
                    let med = median(&mut len);
                    let outside = by_frame.iter().filter(|&&(_, l)| l > USUAL_RANGE * med || l * USUAL_RANGE < med).map(|&(f, _)| f);
                    Bone { name, median_mm: med, std_mm: std, max_over_median: max / med, outside_frames: runs(outside) }
                })
                .collect();
            let mut second = Vec::new();
            for (&f, p) in &frames {
                if let (Some(a), Some(c)) = (frames.get(&(f.wrapping_sub(1))), frames.get(&(f + 1))) {
                    for j in 0..NUM_JOINTS {
                        second.push((point(c.joints[j]) - 2.0 * point(p.joints[j]) + point(a.joints[j])).length() * 1000.0);
                    }
                }
            }
            Motion { person, frames: frames.len(), bones, jitter_mm: median(&mut second) }
        })
        .collect()
}

/// Increasing frame numbers as runs of consecutive ones, (first, last).
pub fn runs(frames: impl IntoIterator<Item = usize>) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for f in frames {
        match out.last_mut() {
            Some(r) if r.1 + 1 == f => r.1 = f,
            _ => out.push((f, f)),
        }
    }
    out
}

/// Distances (px) between reconstructed joints, projected, and their 2D detections.
#[derive(Clone, Debug, Serialize)]
pub struct Reprojection {
    pub mean_px: f64,
    /// Robust to the detector's gross errors (a swapped or lost joint in one view), which a
    /// reconstruction that ignores them still pays for in the mean.
    pub median_px: f64,
    pub per_camera_median_px: Vec<f64>,
    /// Detections compared.
    pub count: usize,
}

impl Reprojection {
    /// The camera whose median error is more than `SUSPECT_FACTOR` times the median of the
    /// others' (and over `SUSPECT_MIN_PX`), with the two medians: a calibration in other
    /// units, a camera facing another way, or a folder that is another camera's.
    pub fn suspect_camera(&self) -> Option<(usize, f64, f64)> {
        let per = &self.per_camera_median_px;
        let (c, worst) = per.iter().copied().enumerate().filter(|e| e.1.is_finite()).max_by(|a, b| a.1.total_cmp(&b.1))?;
        let mut others: Vec<f64> = per.iter().copied().enumerate().filter(|&(k, e)| k != c && e.is_finite()).map(|e| e.1).collect();
        if others.is_empty() {
            return None;
        }
        let rest = median(&mut others);
        (worst > SUSPECT_FACTOR * rest && worst > SUSPECT_MIN_PX).then_some((c, worst, rest))
    }
}

const SUSPECT_FACTOR: f64 = 5.0;
const SUSPECT_MIN_PX: f64 = 30.0;

/// In camera `c`: the 2D person (of frame index `f`) nearest to `pose` projected, by mean
/// distance over its limb joints (0..11) detected with a score of at least `min_score`, and
/// the distance (px) of each of the 14 joints that it detected so.
fn matched(scene: &Scene, c: usize, f: usize, pose: &PoseFrame, min_score: f32) -> Option<[Option<f64>; NUM_JOINTS]> {
    let cam = &scene.cameras[c];
    let proj: Vec<Option<DVec2>> = pose.joints.iter().map(|j| cam.project(point(*j))).collect();
    let errors = |d: &crate::input::scene::Detection2D| -> [Option<f64>; NUM_JOINTS] {
        std::array::from_fn(|j| {
            let k = d.joints[j];
            (k[2] >= min_score).then_some(()).and(proj[j]).map(|q| (q - DVec2::new(k[0] as f64, k[1] as f64)).length())
        })
    };
    let limb_mean = |e: &[Option<f64>; NUM_JOINTS]| {
        let v: Vec<f64> = e[..12].iter().flatten().copied().collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    scene.detections[c][f].iter().map(errors).filter_map(|e| limb_mean(&e).map(|m| (m, e))).min_by(|a, b| a.0.total_cmp(&b.0)).map(|(_, e)| e)
}

/// Per pose and joint, the 2D evidence behind it: the mean reprojection error (px) over the
/// views whose matched 2D person detected the joint with a score of at least `min_score`
/// (NaN where none did), and how many such views there were. Anipose writes the same two
/// columns (`_error`, `_ncams`).
pub fn joint_evidence(scene: &Scene, poses: &[PoseFrame], min_score: f32) -> Vec<[(f32, u32); NUM_JOINTS]> {
    poses
        .iter()
        .map(|p| {
            let f = p.frame - scene.first_frame;
            let mut sum = [(0.0f64, 0u32); NUM_JOINTS];
            for c in 0..scene.cameras.len() {
                if let Some(e) = matched(scene, c, f, p, min_score) {
                    for (j, err) in e.iter().enumerate() {
                        if let Some(err) = err {
                            sum[j].0 += err;
                            sum[j].1 += 1;
                        }
                    }
                }
            }
            sum.map(|(s, n)| (if n > 0 { (s / n as f64) as f32 } else { f32::NAN }, n))
        })
        .collect()
}

/// Each reconstructed joint 0..11 (the limbs, which map to a keypoint directly) of frame t,
/// projected into every camera, against that joint's detection at frame t + `lag` with a score
/// of at least `min_score`; each 2D person is matched to the nearest reprojected pose. A
/// reconstruction that lags the motion fits its evidence better at lag -1 than at 0.
pub fn reprojection(scene: &Scene, poses: &[PoseFrame], min_score: f32, lag: isize) -> Reprojection {
    let mut per_cam: Vec<Vec<f64>> = vec![Vec::new(); scene.cameras.len()];
    for c in 0..scene.cameras.len() {
        for p in poses.iter() {
            let Some(f) = (p.frame - scene.first_frame).checked_add_signed(lag).filter(|&f| f < scene.frames) else { continue };
            if let Some(e) = matched(scene, c, f, p, min_score) {
                per_cam[c].extend(e[..12].iter().flatten());
            }
        }
    }
    let mut all: Vec<f64> = per_cam.concat();
    let count = all.len();
    let mean_px = if count > 0 { all.iter().sum::<f64>() / count as f64 } else { f64::NAN };
    Reprojection { mean_px, median_px: median(&mut all), per_camera_median_px: per_cam.iter_mut().map(|e| median(e)).collect(), count }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A standing pose whose left forearm is stretched to 1.6x in frames 13-14 and folded to
    /// half in frame 20: those frames and no others are outside its usual range.
    #[test]
    fn a_bone_outside_its_usual_range_is_named_with_its_frames() {
        let poses: Vec<PoseFrame> = (10..30)
            .map(|frame| {
                let mut joints = [[0.0f32, 0.0, 1.0, 1.0]; NUM_JOINTS];
                for (j, p) in joints.iter_mut().enumerate() {
                    p[0] = 0.05 * j as f32;
                    p[2] = 0.06 * j as f32;
                }
                let forearm = match frame {
                    13 | 14 => 0.25 * 1.6,
                    20 => 0.125,
                    _ => 0.25 + 0.001 * (frame % 3) as f32,
                };
                joints[L_WRIST] = [joints[L_ELBOW][0], joints[L_ELBOW][1] + forearm, joints[L_ELBOW][2], 1.0];
                PoseFrame { person: 4, frame, joints, views: [2; NUM_JOINTS] }
            })
            .collect();
        let m = &motion(&poses)[0];
        for b in &m.bones {
            let expected: &[(usize, usize)] = if b.name == "forearm_l" { &[(13, 14), (20, 20)] } else { &[] };
            assert_eq!(b.outside_frames, expected, "{}", b.name);
        }
        assert_eq!(runs([1, 2, 3, 7, 9, 10]), [(1, 3), (7, 7), (9, 10)]);
    }
}
