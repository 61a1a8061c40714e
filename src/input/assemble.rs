//! 2D people from BODY_25 peaks and part affinities, per camera and frame: OpenPose's greedy
//! limb-by-limb matching. Then the mapping to the 14-joint model, its head joints from the
//! neck and face keypoints (`head::evidence`).

use crate::model::body::NUM_JOINTS;
use crate::input::body25_peaks::PeakFrame;
use crate::input::scene::Detection2D;

/// BODY_25 joint feeding each of joints 0..12 of the 14-joint model (FORMAT.md of Shelf; 12 is
/// OpenPose's neck). Joint 13, the head centre, comes from the face: `head::evidence`.
pub const BODY25_TO_14: [usize; 13] = [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7, 1];
const NECK: usize = 1;
const NOSE: usize = 0;
const R_SHOULDER: usize = 2;
const L_SHOULDER: usize = 5;
const EYES: [usize; 2] = [15, 16];
const EARS: [usize; 2] = [17, 18];

#[derive(Clone, Debug)]
pub struct AssemblyConfig {
    /// Smallest raw PAF score of a connection.
    pub min_paf: f32,
    /// Fewest assembled joints (of the 13 mapped ones) for a person to be kept.
    pub min_joints: usize,
}

impl Default for AssemblyConfig {
    fn default() -> Self {
        AssemblyConfig { min_paf: 0.05, min_joints: 5 }
    }
}

/// Candidate index per BODY_25 joint for each assembled person.
pub fn assemble(frame: &PeakFrame, paf_pairs: &[[usize; 2]], cfg: &AssemblyConfig) -> Vec<[Option<usize>; 25]> {
    let mut people: Vec<[Option<usize>; 25]> = Vec::new();
    for (k, &[a, b]) in paf_pairs.iter().enumerate() {
        let m = &frame.pafs[k];
        let mut cands: Vec<(f32, usize, usize)> = Vec::new();
        for (i, row) in m.iter().enumerate() {
            for (j, &s) in row.iter().enumerate() {
                if s >= cfg.min_paf {
                    cands.push((s, i, j));
                }
            }
        }
        cands.sort_by(|x, y| y.0.total_cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
        let (mut used_a, mut used_b) = (vec![false; m.len()], vec![false; frame.joints[b].len()]);
        for (_, i, j) in cands {
            if used_a[i] || used_b[j] {
                continue;
            }
            used_a[i] = true;
            used_b[j] = true;
            let pa = people.iter().position(|p| p[a] == Some(i));
            let pb = people.iter().position(|p| p[b] == Some(j));
            match (pa, pb) {
                (Some(p), None) => {
                    if people[p][b].is_none() {
                        people[p][b] = Some(j);
                    }
                }
                (None, Some(q)) => {
                    if people[q][a].is_none() {
                        people[q][a] = Some(i);
                    }
                }
                (Some(p), Some(q)) if p != q => {
                    // Merge two partial people when they claim no joint type twice.
                    if (0..25).all(|t| people[p][t].is_none() || people[q][t].is_none()) {
                        let other = people[q];
                        for t in 0..25 {
                            if other[t].is_some() {
                                people[p][t] = other[t];
                            }
                        }
                        people.remove(q);
                    }
                }
                (None, None) => {
                    let mut p = [None; 25];
                    p[a] = Some(i);
                    p[b] = Some(j);
                    people.push(p);
                }
                _ => {}
            }
        }
    }
    people.retain(|p| BODY25_TO_14.iter().filter(|&&t| p[t].is_some()).count() >= cfg.min_joints);
    people
}

/// The head keypoints of an assembled person (`head::Keypoints`).
fn head_keypoints(frame: &PeakFrame, p: &[Option<usize>; 25]) -> crate::head::Keypoints {
    let at = |t: usize| p[t].map(|i| frame.joints[t][i]);
    crate::head::Keypoints { neck: at(NECK), shoulders: [at(R_SHOULDER), at(L_SHOULDER)], ears: EARS.map(at), eyes: EYES.map(at), nose: at(NOSE) }
}

/// Evidence for joint 13 (the head centre, `head::evidence`) of an assembled person.
pub fn head_centre(frame: &PeakFrame, p: &[Option<usize>; 25]) -> Option<[f32; 3]> {
    crate::head::evidence(&head_keypoints(frame, p)).1
}

/// The 14-joint detection of an assembled person.
pub fn to_detection(frame: &PeakFrame, p: &[Option<usize>; 25]) -> Detection2D {
    let mut joints = [[0.0f32; 3]; NUM_JOINTS];
    for (j, &t) in BODY25_TO_14.iter().enumerate() {
        if let Some(i) = p[t] {
            joints[j] = frame.joints[t][i];
        }
    }
    let (neck, head) = crate::head::evidence(&head_keypoints(frame, p));
    for (j, e) in [(crate::model::body::NECK, neck), (crate::model::body::HEAD_TOP, head)] {
        if let Some(e) = e {
            joints[j] = e;
        }
    }
    Detection2D { joints }
}
