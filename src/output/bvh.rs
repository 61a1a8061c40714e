//! BVH (Biovision hierarchy: Blender, MotionBuilder, Unity), one `person_<id>.bvh` per person.
//!
//! The skeleton is a tree on the 14 joints, rooted at the hip centre (`Hips`, the midpoint of
//! the hips), metres, y up (`up::Up::to_y_up`), the person facing +Z in the rest pose (their
//! right at -X), legs and arms hanging. Offsets are the person's own bone lengths, the median
//! over the frames where both joints are placed, constant over the clip. Three joints have no
//! length (`Spine` at the hip centre, `RightCollar` / `LeftCollar` at the neck): they let the
//! spine and each shoulder turn on their own, so that every bone's direction is the
//! reconstruction's exactly and the joints differ from poses.json only by how far the bones'
//! lengths vary from their medians (`Residual`). The End Sites (a foot ahead of each ankle, a
//! hand beyond each wrist, a tip above the head) are for display only.
//!
//! Rotations per frame: each joint's the least rotation, relative to its parent's, that turns
//! its bone from the rest direction onto the reconstructed one (the hips': the hip axis
//! exactly, the spine as near as it goes); channels `Zrotation Xrotation Yrotation`
//! (R = Rz Rx Ry), degrees. BVH has no gaps: a frame the person was not reconstructed, or a
//! joint written as a gap, is filled by linear interpolation between the joint's nearest
//! placed frames (held before the first and after the last).

use crate::model::body::*;
use crate::error::{Error, Result};
use glam::{DMat3, DQuat, DVec3};
use std::collections::BTreeMap;
use std::fmt::Write;

/// One person's joints (x, y, z in the y-up frame, confidence) per frame.
pub type Track = BTreeMap<usize, [[f32; 4]; NUM_JOINTS]>;

/// A BVH joint: its name, parent (index into `TREE`), the body joint at its position (None:
/// the hip centre), and the body joint its one directed bone ends at.
struct Node {
    name: &'static str,
    parent: Option<usize>,
    at: Option<usize>,
    /// The bone this node's rotation directs: to this body joint (None: nothing below it).
    directs: Option<usize>,
    /// The End Site's offset in the rest pose, metres.
    tip: Option<[f64; 3]>,
}

const TREE: [Node; 18] = [
    Node { name: "Hips", parent: None, at: None, directs: None, tip: None },
    Node { name: "RightUpLeg", parent: Some(0), at: Some(R_HIP), directs: Some(R_KNEE), tip: None },
    Node { name: "RightLeg", parent: Some(1), at: Some(R_KNEE), directs: Some(R_ANKLE), tip: None },
    Node { name: "RightFoot", parent: Some(2), at: Some(R_ANKLE), directs: None, tip: Some([0.0, -0.05, 0.12]) },
    Node { name: "LeftUpLeg", parent: Some(0), at: Some(L_HIP), directs: Some(L_KNEE), tip: None },
    Node { name: "LeftLeg", parent: Some(4), at: Some(L_KNEE), directs: Some(L_ANKLE), tip: None },
    Node { name: "LeftFoot", parent: Some(5), at: Some(L_ANKLE), directs: None, tip: Some([0.0, -0.05, 0.12]) },
    Node { name: "Spine", parent: Some(0), at: None, directs: Some(NECK), tip: None },
    Node { name: "Neck", parent: Some(7), at: Some(NECK), directs: Some(HEAD_TOP), tip: None },
    Node { name: "Head", parent: Some(8), at: Some(HEAD_TOP), directs: None, tip: Some([0.0, 0.05, 0.0]) },
    Node { name: "RightCollar", parent: Some(8), at: Some(NECK), directs: Some(R_SHOULDER), tip: None },
    Node { name: "RightArm", parent: Some(10), at: Some(R_SHOULDER), directs: Some(R_ELBOW), tip: None },
    Node { name: "RightForeArm", parent: Some(11), at: Some(R_ELBOW), directs: Some(R_WRIST), tip: None },
    Node { name: "RightHand", parent: Some(12), at: Some(R_WRIST), directs: None, tip: Some([0.0, -0.08, 0.0]) },
    Node { name: "LeftCollar", parent: Some(8), at: Some(NECK), directs: Some(L_SHOULDER), tip: None },
    Node { name: "LeftArm", parent: Some(14), at: Some(L_SHOULDER), directs: Some(L_ELBOW), tip: None },
    Node { name: "LeftForeArm", parent: Some(15), at: Some(L_ELBOW), directs: Some(L_WRIST), tip: None },
    Node { name: "LeftHand", parent: Some(16), at: Some(L_WRIST), directs: None, tip: Some([0.0, -0.08, 0.0]) },
];

/// Rest directions of the bones ending at each body joint (from its parent node's position).
fn rest_direction(joint: usize) -> DVec3 {
    match joint {
        R_HIP => -DVec3::X,
        L_HIP => DVec3::X,
        NECK | HEAD_TOP => DVec3::Y,
        R_SHOULDER => DVec3::new(-1.0, -0.3, 0.0).normalize(),
        L_SHOULDER => DVec3::new(1.0, -0.3, 0.0).normalize(),
        _ => -DVec3::Y,
    }
}

/// Typical adult lengths (metres) for a bone the clip never places both joints of.
fn default_length(joint: usize) -> f64 {
    match joint {
        R_HIP | L_HIP => 0.1,
        R_KNEE | L_KNEE | R_ANKLE | L_ANKLE => 0.42,
        NECK => 0.6,
        HEAD_TOP => 0.2,
        R_SHOULDER | L_SHOULDER => 0.2,
        _ => 0.27,
    }
}

/// How far the written joints are from the reconstruction's (metres), over the joints it placed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Residual {
    pub median_m: f64,
    pub max_m: f64,
}

fn p3(j: &[f32; 4]) -> Option<DVec3> {
    j[..3].iter().all(|v| v.is_finite()).then(|| DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64))
}

/// Positions per frame from first to last, gaps filled (module doc); with which were placed.
fn filled(track: &Track) -> (Vec<[DVec3; NUM_JOINTS]>, Vec<[bool; NUM_JOINTS]>) {
    let (first, last) = (*track.keys().next().unwrap(), *track.keys().last().unwrap());
    let n = last - first + 1;
    let mut pos = vec![[DVec3::ZERO; NUM_JOINTS]; n];
    let mut placed = vec![[false; NUM_JOINTS]; n];
    for k in 0..NUM_JOINTS {
        let known: Vec<(usize, DVec3)> = track.iter().filter_map(|(&f, j)| p3(&j[k]).map(|p| (f - first, p))).collect();
        for &(i, p) in &known {
            pos[i][k] = p;
            placed[i][k] = true;
        }
        if known.is_empty() {
            continue;
        }
        let mut next = 0;
        for (i, frame) in pos.iter_mut().enumerate() {
            while next < known.len() && known[next].0 < i {
                next += 1;
            }
            frame[k] = match (next.checked_sub(1).map(|a| known[a]), known.get(next)) {
                (_, Some(&(b, pb))) if b == i => pb,
                (Some((a, pa)), Some(&(b, pb))) => pa.lerp(pb, (i - a) as f64 / (b - a) as f64),
                (Some((_, pa)), None) => pa,
                (None, Some(&(_, pb))) => pb,
                (None, None) => unreachable!(),
            };
        }
    }
    (pos, placed)
}

/// The hip centre.
fn centre(p: &[DVec3; NUM_JOINTS]) -> DVec3 {
    (p[R_HIP] + p[L_HIP]) * 0.5
}

/// The position of node `n`'s parent end of its directed bone (its own position).
fn node_pos(n: &Node, p: &[DVec3; NUM_JOINTS]) -> DVec3 {
    n.at.map(|j| p[j]).unwrap_or_else(|| centre(p))
}

/// Median length of each bone (indexed by the body joint it ends at), over frames with both
/// ends placed; the mirrored bone's, else a typical adult's, where none is.
fn lengths(pos: &[[DVec3; NUM_JOINTS]], placed: &[[bool; NUM_JOINTS]]) -> [f64; NUM_JOINTS] {
    let mut per: [Vec<f64>; NUM_JOINTS] = Default::default();
    for (p, ok) in pos.iter().zip(placed) {
        for n in &TREE {
            if let Some(end) = n.directs {
                let start_ok = n.at.map(|j| ok[j]).unwrap_or(ok[R_HIP] && ok[L_HIP]);
                if start_ok && ok[end] {
                    per[end].push((p[end] - node_pos(n, p)).length());
                }
            }
        }
        if ok[R_HIP] && ok[L_HIP] {
            let half = (p[R_HIP] - p[L_HIP]).length() / 2.0;
            per[R_HIP].push(half);
            per[L_HIP].push(half);
        }
    }
    let m: Vec<Option<f64>> = per.iter_mut().map(|v| crate::model::skeleton::median(v)).collect();
    std::array::from_fn(|j| m[j].or(m[mirror(j)]).unwrap_or_else(|| default_length(j)))
}

/// The rest offset of node `i` from its parent, metres.
fn offset(i: usize, len: &[f64; NUM_JOINTS]) -> DVec3 {
    let n = &TREE[i];
    let Some(parent) = n.parent else { return DVec3::ZERO };
    match (TREE[parent].directs, n.at) {
        // Hips to the hip joints: the half pelvis.
        (None, Some(j)) if parent == 0 => rest_direction(j) * len[j],
        (Some(end), Some(j)) if end == j => rest_direction(j) * len[j],
        // Zero-length nodes at their parent's position (Spine, the collars).
        _ => DVec3::ZERO,
    }
}

/// The least rotation taking unit `from` onto the direction of `to` (identity for a zero `to`).
fn arc(from: DVec3, to: DVec3) -> DMat3 {
    let t = to.normalize_or_zero();
    if t == DVec3::ZERO {
        return DMat3::IDENTITY;
    }
    if from.dot(t) < -1.0 + 1e-12 {
        return DMat3::from_axis_angle(from.any_orthonormal_vector(), std::f64::consts::PI);
    }
    DMat3::from_quat(DQuat::from_rotation_arc(from, t))
}

/// An orthonormal frame with `a`'s direction first and `b` made orthogonal to it second.
fn frame(a: DVec3, b: DVec3) -> Option<DMat3> {
    let x = a.normalize_or_zero();
    let z = x.cross(b).normalize_or_zero();
    (x != DVec3::ZERO && z != DVec3::ZERO).then(|| DMat3::from_cols(x, z.cross(x), z))
}

/// Global rotations of the nodes at one frame.
fn rotations(p: &[DVec3; NUM_JOINTS]) -> [DMat3; TREE.len()] {
    let mut g = [DMat3::IDENTITY; TREE.len()];
    // Rest: hip axis +X, spine +Y; the frame is the identity there.
    g[0] = frame(p[L_HIP] - p[R_HIP], p[NECK] - centre(p)).unwrap_or(DMat3::IDENTITY);
    for i in 1..TREE.len() {
        let n = &TREE[i];
        let parent = g[n.parent.unwrap()];
        g[i] = match n.directs {
            Some(end) => parent * arc(rest_direction(end), parent.transpose() * (p[end] - node_pos(n, p))),
            None => parent,
        };
    }
    g
}

/// Z, X, Y angles (radians) of R = Rz Rx Ry.
fn zxy_angles(r: &DMat3) -> [f64; 3] {
    let e = |i: usize, j: usize| r.col(j)[i];
    let x = e(2, 1).clamp(-1.0, 1.0).asin();
    if e(2, 1).abs() < 1.0 - 1e-9 {
        [(-e(0, 1)).atan2(e(1, 1)), x, (-e(2, 0)).atan2(e(2, 2))]
    } else {
        [e(1, 0).atan2(e(0, 0)), x, 0.0]
    }
}

/// R = Rz Rx Ry of Z, X, Y angles (radians): what a BVH reader does with the channels (the
/// tests' inverse of `zxy_angles`).
#[cfg(test)]
fn zxy_matrix(a: [f64; 3]) -> DMat3 {
    DMat3::from_rotation_z(a[0]) * DMat3::from_rotation_x(a[1]) * DMat3::from_rotation_y(a[2])
}

/// The BVH file of one person, and how far its joints are from the track's.
pub fn write(track: &Track, fps: f32) -> Result<(String, Residual)> {
    if track.is_empty() {
        return Err(Error::Config("a BVH needs at least one frame".into()));
    }
    let (pos, placed) = filled(track);
    let len = lengths(&pos, &placed);
    let mut s = String::from("HIERARCHY\n");
    fn node(s: &mut String, i: usize, depth: usize, len: &[f64; NUM_JOINTS]) {
        let pad = "  ".repeat(depth);
        let o = offset(i, len);
        let n = &TREE[i];
        let _ = writeln!(s, "{pad}{} {}\n{pad}{{\n{pad}  OFFSET {:.6} {:.6} {:.6}", if n.parent.is_none() { "ROOT" } else { "JOINT" }, n.name, o.x, o.y, o.z);
        let channels = if n.parent.is_none() { "6 Xposition Yposition Zposition" } else { "3" };
        let _ = writeln!(s, "{pad}  CHANNELS {channels} Zrotation Xrotation Yrotation");
        for c in (0..TREE.len()).filter(|&c| TREE[c].parent == Some(i)) {
            node(s, c, depth + 1, len);
        }
        if let Some(t) = n.tip {
            let _ = writeln!(s, "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {:.6} {:.6} {:.6}\n{pad}  }}", t[0], t[1], t[2]);
        }
        let _ = writeln!(s, "{pad}}}");
    }
    node(&mut s, 0, 0, &len);
    let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: {:.8}", pos.len(), 1.0 / fps as f64);
    let mut errors = Vec::new();
    for (p, ok) in pos.iter().zip(&placed) {
        let g = rotations(p);
        let root = centre(p);
        let _ = write!(s, "{:.6} {:.6} {:.6}", root.x, root.y, root.z);
        for i in 0..TREE.len() {
            let local = match TREE[i].parent {
                Some(parent) => g[parent].transpose() * g[i],
                None => g[i],
            };
            for a in zxy_angles(&local) {
                let _ = write!(s, " {:.6}", a.to_degrees());
            }
        }
        s.push('\n');
        // The joints as a reader places them, against the reconstruction's.
        let mut at = [DVec3::ZERO; TREE.len()];
        for i in 0..TREE.len() {
            at[i] = match TREE[i].parent {
                Some(parent) => at[parent] + g[parent] * offset(i, &len),
                None => root,
            };
            if let Some(j) = TREE[i].at.filter(|&j| ok[j]) {
                errors.push((at[i] - p[j]).length());
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let residual = Residual { median_m: errors.get(errors.len() / 2).copied().unwrap_or(0.0), max_m: errors.last().copied().unwrap_or(0.0) };
    Ok((s, residual))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zxy_angles_invert_zxy_matrix() {
        for a in [[0.3, -0.4, 1.2], [-2.5, 1.1, -0.2], [0.0, 0.0, 0.0], [3.0, -1.5, 2.0]] {
            let back = zxy_matrix(zxy_angles(&zxy_matrix(a)));
            assert!((back - zxy_matrix(a)).to_cols_array().iter().all(|v| v.abs() < 1e-9), "{a:?}");
        }
    }

    #[test]
    fn every_bone_direction_is_kept() {
        // A bent, turned pose: with the bones at their medians (one frame), FK gives it back.
        let mut j = [[0.0f32; 4]; NUM_JOINTS];
        let pts: [[f32; 3]; NUM_JOINTS] = [
            [-0.2, 0.1, 0.3], [-0.15, 0.5, 0.1], [-0.1, 0.95, 0.0], [0.12, 0.93, 0.05], [0.2, 0.5, -0.1], [0.25, 0.08, 0.0],
            [-0.3, 1.6, 0.4], [-0.35, 1.3, 0.2], [-0.2, 1.45, 0.0], [0.2, 1.47, 0.03], [0.4, 1.3, 0.1], [0.5, 1.55, 0.3],
            [0.0, 1.62, 0.05], [0.02, 1.85, 0.06],
        ];
        for k in 0..NUM_JOINTS {
            j[k] = [pts[k][0], pts[k][1], pts[k][2], 1.0];
        }
        let track: Track = [(7, j)].into_iter().collect();
        let (text, r) = write(&track, 30.0).unwrap();
        // The hips are symmetric about their centre by construction; the rest is exact.
        assert!(r.max_m < 1e-6, "{r:?}");
        assert_eq!(text.matches("JOINT").count() + text.matches("ROOT").count(), TREE.len());
    }
}
