//! The one head rule, for every input. Detectors do not see the head joints the evaluation
//! datasets annotate (Shelf's and Campus's bottom_head, at the chin, and top_head, the top of
//! the skull); they see a neck (or the shoulders around it) and the face: nose, eyes, ears. So
//! posefuse reconstructs what they see and derives the annotated joints from it in 3D:
//!
//! - in 2D, per detected person (`evidence`): joint 12's evidence is the detector's neck, else
//!   the shoulders' midpoint (the same point within 3 mm in 3D on Shelf); joint 13's is the
//!   head centre: the ears' midpoint (one ear where only one is found), else the eyes', else the
//!   nose. Every keypoint layout and the heat-map PNGs use this.
//! - in 3D, on the reconstruction (`to_annotated`): bottom_head = neck + `BOTTOM` and top_head
//!   = head centre + `TOP`, each an offset along the torso's axis (up) and the way the
//!   shoulders face (forward). The torso's axis runs from the hips' midpoint to the shoulders'
//!   midpoint, so the rule needs no world up and follows a person who bends; forward is up x
//!   (right shoulder - left shoulder).
//!
//! The offsets are where the published conversions put the head (VoxelPose's and mvpose's
//! evaluation code, which blend the shoulders' midpoint and the nose with factors set in
//! Shelf's world axes), expressed in the body's own frame: computed with keypoints
//! triangulated from Shelf's real detections (frames 300-449, both actors), VoxelPose's
//! bottom_head stands 10.7 cm above the neck and 6.9 cm in front of it, its top_head 6.8 cm
//! above the ears' midpoint and 5.9 cm in front (mvpose's: 8.9 and 9.6, 6.8 and 7.3). Shelf's
//! own annotators disagree by 8 cm on the top of the head (13.0 cm above the ears for actor 1,
//! 5.3 cm for actor 3), and these offsets sit between them. `to_detected` is the exact inverse
//! (the frame depends only on the shoulders and hips, which the rule leaves alone), for the
//! synthetic detector and the paper's convention.

use crate::model::body::{HEAD_TOP, L_HIP, L_SHOULDER, NECK, NUM_JOINTS, R_HIP, R_SHOULDER};
use glam::DVec3;

/// From the detected neck to the annotated bottom_head: (up the torso, forward), metres.
const BOTTOM: (f64, f64) = (0.10, 0.07);
/// From the detected head centre to the annotated top_head.
const TOP: (f64, f64) = (0.07, 0.06);

/// The face and shoulder keypoints of one detected person, (x px, y px, score), where found.
#[derive(Clone, Copy, Debug, Default)]
pub struct Keypoints {
    pub neck: Option<[f32; 3]>,
    pub shoulders: [Option<[f32; 3]>; 2],
    pub ears: [Option<[f32; 3]>; 2],
    pub eyes: [Option<[f32; 3]>; 2],
    pub nose: Option<[f32; 3]>,
}

/// The centre of the points found, with the smallest of their scores.
fn centre(points: &[Option<[f32; 3]>]) -> Option<[f32; 3]> {
    let found: Vec<[f32; 3]> = points.iter().flatten().copied().collect();
    if found.is_empty() {
        return None;
    }
    let n = found.len() as f32;
    Some([found.iter().map(|p| p[0]).sum::<f32>() / n, found.iter().map(|p| p[1]).sum::<f32>() / n, found.iter().map(|p| p[2]).fold(1.0, f32::min)])
}

/// 2D evidence for joints 12 (the neck) and 13 (the head centre) of one detected person.
pub fn evidence(k: &Keypoints) -> (Option<[f32; 3]>, Option<[f32; 3]>) {
    let neck = k.neck.or_else(|| if k.shoulders.iter().all(Option::is_some) { centre(&k.shoulders) } else { None });
    let head = centre(&k.ears).or_else(|| if k.eyes.iter().all(Option::is_some) { centre(&k.eyes) } else { None }).or(k.nose);
    (neck, head)
}

fn point(j: [f32; 4]) -> DVec3 {
    DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)
}

/// The offsets from the detected neck and head centre to the annotated bottom and top head,
/// in the pose's own frame (None where the torso is too short to give one).
fn offsets(p: &[DVec3; NUM_JOINTS]) -> Option<[DVec3; 2]> {
    let sh = (p[R_SHOULDER] + p[L_SHOULDER]) * 0.5;
    let hip = (p[R_HIP] + p[L_HIP]) * 0.5;
    let up = (sh - hip).try_normalize().filter(|_| (sh - hip).length() > 0.1)?;
    let forward = up.cross(p[R_SHOULDER] - p[L_SHOULDER]).try_normalize().unwrap_or(DVec3::ZERO);
    Some([BOTTOM, TOP].map(|(u, f)| up * u + forward * f))
}

fn shift(joints: &mut [[f32; 4]; NUM_JOINTS], sign: f64) {
    let Some(o) = offsets(&joints.map(point)) else { return };
    for (j, o) in [(NECK, o[0]), (HEAD_TOP, o[1])] {
        for k in 0..3 {
            joints[j][k] = (joints[j][k] as f64 + sign * o[k]) as f32;
        }
    }
}

/// Detected neck and head centre -> the annotated bottom_head and top_head (module doc).
pub fn to_annotated(joints: &mut [[f32; 4]; NUM_JOINTS]) {
    shift(joints, 1.0);
}

/// The inverse of `to_annotated`.
pub fn to_detected(joints: &mut [[f32; 4]; NUM_JOINTS]) {
    shift(joints, -1.0);
}

/// `to_detected` of a pose in f64 (ground truth), for the synthetic detector.
pub fn detected_points(mut p: [DVec3; NUM_JOINTS]) -> [DVec3; NUM_JOINTS] {
    if let Some(o) = offsets(&p) {
        p[NECK] -= o[0];
        p[HEAD_TOP] -= o[1];
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn upright() -> [[f32; 4]; NUM_JOINTS] {
        let mut j = [[0.0f32; 4]; NUM_JOINTS];
        // Facing +x, z up: the right side at -y.
        j[R_SHOULDER] = [0.0, -0.2, 1.4, 1.0];
        j[L_SHOULDER] = [0.0, 0.2, 1.4, 1.0];
        j[R_HIP] = [0.0, -0.1, 0.9, 1.0];
        j[L_HIP] = [0.0, 0.1, 0.9, 1.0];
        j[NECK] = [0.0, 0.0, 1.4, 1.0];
        j[HEAD_TOP] = [-0.02, 0.0, 1.62, 1.0];
        j
    }

    #[test]
    fn the_rule_raises_along_the_torso_forward_of_the_shoulders_and_inverts() {
        let mut j = upright();
        to_annotated(&mut j);
        let d = |a: [f32; 4], b: [f32; 4]| DVec3::new((a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64);
        assert!((d(j[NECK], upright()[NECK]) - DVec3::new(BOTTOM.1, 0.0, BOTTOM.0)).length() < 1e-6);
        assert!((d(j[HEAD_TOP], upright()[HEAD_TOP]) - DVec3::new(TOP.1, 0.0, TOP.0)).length() < 1e-6);
        assert_eq!(j[R_HIP], upright()[R_HIP]);
        to_detected(&mut j);
        for (a, b) in j.iter().zip(upright().iter()) {
            assert!(d(*a, *b).length() < 1e-6);
        }
        // A person lying along +x: "up" is the torso's axis, not the world's z.
        let mut lying = upright();
        for p in lying.iter_mut() {
            let (x, z) = (p[0], p[2]);
            *p = [z, p[1], -x + 0.3, p[3]];
        }
        let before = lying[HEAD_TOP];
        to_annotated(&mut lying);
        assert!((lying[HEAD_TOP][0] - before[0] - TOP.0 as f32).abs() < 1e-6, "{:?} -> {:?}", before, lying[HEAD_TOP]);
    }

    #[test]
    fn evidence_falls_back_in_order() {
        let p = |x: f32, s: f32| Some([x, 0.0, s]);
        let k = Keypoints { neck: None, shoulders: [p(0.0, 0.9), p(10.0, 0.5)], ears: [None, p(20.0, 0.8)], eyes: [p(30.0, 1.0), p(40.0, 1.0)], nose: p(50.0, 1.0) };
        let (neck, head) = evidence(&k);
        assert_eq!(neck, Some([5.0, 0.0, 0.5]));
        assert_eq!(head, Some([20.0, 0.0, 0.8]), "one ear is enough");
        let (_, head) = evidence(&Keypoints { ears: [None, None], ..k });
        assert_eq!(head, Some([35.0, 0.0, 1.0]));
        let (neck, head) = evidence(&Keypoints { shoulders: [None, p(10.0, 0.5)], ears: [None, None], eyes: [None, p(40.0, 1.0)], ..k });
        assert_eq!((neck, head), (None, Some([50.0, 0.0, 1.0])), "half a pair is not a centre");
    }
}
