//! 2D people from BODY_25 peaks and part affinities, per camera and frame: OpenPose's greedy
//! limb-by-limb matching. Then the mapping to the 14-joint model, with a top-of-head point
//! derived from the face keypoints.

use crate::body::NUM_JOINTS;
use crate::io::body25_peaks::PeakFrame;
use crate::scene::Detection2D;

/// BODY_25 joint feeding each of joints 0..12 of the 14-joint model (FORMAT.md of Shelf; 12,
/// bottom_head, is OpenPose's neck). Joint 13, top_head, has no counterpart: see `top_head`.
pub const BODY25_TO_14: [usize; 13] = [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7, 1];
const NECK: usize = 1;
const NOSE: usize = 0;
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

/// Evidence for the head joint (the 14-joint model's top_head): the head centre, the ears'
/// midpoint (else the eyes', else the nose), at about the level where OpenPose puts its head.
/// Like the paper, we leave the ground truth's top-of-head convention to the evaluation's
/// head offset (fixed 10 cm, or learned). Measured on Shelf 300-449: extrapolating to the top
/// in 2D (VoxelPose's 1.5 centre - 0.5 neck) gave a 11-12 cm median 3D error on that joint,
/// the centre raised 10 cm a smaller one. The score is the smallest score used.
pub fn top_head(frame: &PeakFrame, p: &[Option<usize>; 25]) -> Option<[f32; 3]> {
    let at = |t: usize| p[t].map(|i| frame.joints[t][i]);
    let neck = at(NECK)?;
    let centre = |pts: Vec<[f32; 3]>| -> Option<[f32; 3]> {
        if pts.is_empty() {
            return None;
        }
        let n = pts.len() as f32;
        Some([pts.iter().map(|q| q[0]).sum::<f32>() / n, pts.iter().map(|q| q[1]).sum::<f32>() / n, pts.iter().map(|q| q[2]).fold(1.0, f32::min)])
    };
    let hc = centre(EARS.iter().filter_map(|&t| at(t)).collect())
        .or_else(|| centre(EYES.iter().filter_map(|&t| at(t)).collect()))
        .or_else(|| at(NOSE))?;
    Some([hc[0], hc[1], hc[2].min(neck[2])])
}

/// The 14-joint detection of an assembled person.
pub fn to_detection(frame: &PeakFrame, p: &[Option<usize>; 25]) -> Detection2D {
    let mut joints = [[0.0f32; 3]; NUM_JOINTS];
    for (j, &t) in BODY25_TO_14.iter().enumerate() {
        if let Some(i) = p[t] {
            joints[j] = frame.joints[t][i];
        }
    }
    if let Some(h) = top_head(frame, p) {
        joints[crate::body::HEAD_TOP] = h;
    }
    Detection2D { joints }
}
