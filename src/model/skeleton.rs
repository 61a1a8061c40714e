//! The skeleton the limb factors know: the bones of the 14-joint body, and each person's own
//! bone lengths, estimated from the data.
//!
//! The bones form a tree over the joints the detectors see (`head`: joint 12 is the neck at the
//! shoulders' midpoint, joint 13 the head centre) plus the pelvis, which closes one loop: shins,
//! thighs, forearms, upper arms; the flanks (shoulder to hip) and the shoulder links (neck to
//! shoulder) that tie the limbs to the torso; the pelvis (hip to hip) and the head link (neck to
//! head centre).
//!
//! A person's length of a bone is the median of its length over the frames where both joints
//! are well placed (the estimate the caller gives, with its own test of "well placed"), drawn
//! towards the median of the mirrored bone by as many frames as `POOL_FRAMES` (left and right
//! limbs differ by a centimetre or two, their estimates on a few frames by more), and kept within
//! `PRIOR_BAND` of the person's stature times the bone's share of it. The stature is the median
//! over the well-measured bones of length / share; a bone measured on fewer than `MIN_FRAMES`
//! frames or `MIN_FRAME_SHARE` of the person's takes its mirror's length, else its share of the
//! stature, a person with no well-measured bone `STATURE_M`. The
//! shares are the anthropometric segment lengths of Drillis and Contini as fractions of stature
//! (Winter, Biomechanics and Motor Control of Human Movement), with the torso links measured on
//! detector keypoints (Shelf, the Pose2Sim demo).

use crate::associate::PersonFrame;
use crate::model::body::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoneKind {
    /// Shins, thighs, forearms, upper arms: rigid.
    Limb,
    /// The flanks, shoulder links, pelvis and head link: they bend and twist a little.
    Torso,
}

#[derive(Clone, Copy, Debug)]
pub struct Bone {
    pub name: &'static str,
    pub a: usize,
    pub b: usize,
    pub kind: BoneKind,
    /// Length as a fraction of stature.
    pub share: f64,
    /// The same bone on the other side.
    pub mirror: Option<usize>,
}

const fn bone(name: &'static str, a: usize, b: usize, kind: BoneKind, share: f64, mirror: Option<usize>) -> Bone {
    Bone { name, a, b, kind, share, mirror }
}

pub const BONES: [Bone; 14] = {
    use BoneKind::*;
    [
        bone("shin_r", R_KNEE, R_ANKLE, Limb, 0.246, Some(1)),
        bone("shin_l", L_KNEE, L_ANKLE, Limb, 0.246, Some(0)),
        bone("thigh_r", R_HIP, R_KNEE, Limb, 0.245, Some(3)),
        bone("thigh_l", L_HIP, L_KNEE, Limb, 0.245, Some(2)),
        bone("forearm_r", R_ELBOW, R_WRIST, Limb, 0.146, Some(5)),
        bone("forearm_l", L_ELBOW, L_WRIST, Limb, 0.146, Some(4)),
        bone("upper_arm_r", R_SHOULDER, R_ELBOW, Limb, 0.186, Some(7)),
        bone("upper_arm_l", L_SHOULDER, L_ELBOW, Limb, 0.186, Some(6)),
        bone("flank_r", R_SHOULDER, R_HIP, Torso, 0.30, Some(9)),
        bone("flank_l", L_SHOULDER, L_HIP, Torso, 0.30, Some(8)),
        bone("shoulder_r", NECK, R_SHOULDER, Torso, 0.11, Some(11)),
        bone("shoulder_l", NECK, L_SHOULDER, Torso, 0.11, Some(10)),
        bone("pelvis", R_HIP, L_HIP, Torso, 0.12, None),
        bone("head", NECK, HEAD_TOP, Torso, 0.13, None),
    ]
};

pub const NUM_BONES: usize = BONES.len();

/// The bone (index into `BONES`) joining joints `a` and `b`, either way round.
pub fn bone_between(a: usize, b: usize) -> Option<usize> {
    BONES.iter().position(|k| (k.a, k.b) == (a, b) || (k.a, k.b) == (b, a))
}

/// The joint next to `j` towards the neck along the bones' tree (None for the neck itself).
pub fn parent(j: usize) -> Option<usize> {
    Some(match j {
        R_ANKLE => R_KNEE,
        R_KNEE => R_HIP,
        R_HIP => R_SHOULDER,
        L_ANKLE => L_KNEE,
        L_KNEE => L_HIP,
        L_HIP => L_SHOULDER,
        R_WRIST => R_ELBOW,
        R_ELBOW => R_SHOULDER,
        L_WRIST => L_ELBOW,
        L_ELBOW => L_SHOULDER,
        R_SHOULDER | L_SHOULDER | HEAD_TOP => NECK,
        _ => return None,
    })
}

/// Frames of the mirrored bone's median that a side's median is drawn towards.
const POOL_FRAMES: f64 = 20.0;
/// Fewest frames for a bone's own median to count ...
pub const MIN_FRAMES: usize = 5;
/// ... and the least share of the person's frames: a bone measured on a few frames of hundreds
/// is measured where its joints were seen unusually, often wrongly (on the Panoptic clip, a
/// man whose ankles two views saw in 12 of 600 frames, on a neighbour's, shins of 0.28 m
/// against thighs of 0.38 m); it takes its mirror's or its share of the stature instead.
const MIN_FRAME_SHARE: f64 = 0.1;
/// A length stays within [1 / PRIOR_BAND, PRIOR_BAND] of share x stature.
const PRIOR_BAND: f64 = 1.35;
/// The stature of a person with no well-measured bone, metres.
pub const STATURE_M: f64 = 1.70;

/// The upper median (sorts `v`); None when empty.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Bone lengths, `[person * NUM_BONES + bone]` metres, for `people` people: `points[v]` is a
/// placement of variable v (person-frame `v / NUM_JOINTS`, joint `v % NUM_JOINTS`) and
/// `reliable[v]` whether it counts (module doc).
pub fn lengths(pfs: &[PersonFrame], people: usize, points: &[[f32; 3]], reliable: &[bool]) -> Vec<f32> {
    let mut samples: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); NUM_BONES]; people];
    for (i, pf) in pfs.iter().enumerate() {
        for (k, b) in BONES.iter().enumerate() {
            let (va, vb) = (i * NUM_JOINTS + b.a, i * NUM_JOINTS + b.b);
            if reliable[va] && reliable[vb] {
                let (p, q) = (points[va], points[vb]);
                let d = ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64).hypot((p[2] - q[2]) as f64);
                samples[pf.person][k].push(d);
            }
        }
    }
    let mut frames = vec![0usize; people];
    for pf in pfs {
        frames[pf.person] += 1;
    }
    let mut out = Vec::with_capacity(people * NUM_BONES);
    for (person, frames) in samples.iter_mut().zip(frames) {
        let own: Vec<(usize, Option<f64>)> = person.iter_mut().map(|s| (s.len(), median(s))).collect();
        let enough = MIN_FRAMES.max((MIN_FRAME_SHARE * frames as f64).ceil() as usize);
        let measured = |k: usize| own[k].1.filter(|_| own[k].0 >= enough);
        let mut statures: Vec<f64> = (0..NUM_BONES).filter_map(|k| measured(k).map(|l| l / BONES[k].share)).collect();
        let stature = median(&mut statures).unwrap_or(STATURE_M);
        for (k, b) in BONES.iter().enumerate() {
            let prior = b.share * stature;
            let pooled = |l: f64, n: usize| match b.mirror.and_then(|m| measured(m).map(|ml| (ml, own[m].0))) {
                Some((ml, _)) => (n as f64 * l + POOL_FRAMES * ml) / (n as f64 + POOL_FRAMES),
                None => l,
            };
            let l = match (measured(k), b.mirror.and_then(measured)) {
                (Some(l), _) => pooled(l, own[k].0),
                (None, Some(ml)) => ml,
                (None, None) => prior,
            };
            out.push(l.clamp(prior / PRIOR_BAND, prior * PRIOR_BAND) as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bones_are_a_tree_and_the_pelvis() {
        // 14 joints and 13 bones of a tree need every joint reached; the pelvis is the 14th.
        let mut parent: Vec<usize> = (0..NUM_JOINTS).collect();
        fn find(p: &mut Vec<usize>, x: usize) -> usize {
            if p[x] != x {
                let r = find(p, p[x]);
                p[x] = r;
            }
            p[x]
        }
        let mut loops = 0;
        for b in &BONES {
            let (ra, rb) = (find(&mut parent, b.a), find(&mut parent, b.b));
            if ra == rb {
                loops += 1;
            } else {
                parent[ra] = rb;
            }
            let tree_edge = super::parent(b.a) == Some(b.b) || super::parent(b.b) == Some(b.a);
            assert!(tree_edge || b.name == "pelvis", "{}: not an edge of the tree `parent` walks", b.name);
            if let Some(m) = b.mirror {
                assert_eq!(BONES[m].mirror, Some(BONES.iter().position(|x| x.name == b.name).unwrap()), "{}", b.name);
                assert_eq!((mirror(b.a), mirror(b.b)), (BONES[m].a, BONES[m].b), "{}", b.name);
            }
        }
        assert_eq!(loops, 1);
        let root = find(&mut parent, 0);
        assert!((0..NUM_JOINTS).all(|j| find(&mut parent, j) == root));
    }

    /// A pose with the given bone lengths (the tree's; the pelvis follows from them).
    fn pose(len: &[f64; NUM_BONES]) -> [[f32; 3]; NUM_JOINTS] {
        let mut p = [[f32::NAN; 3]; NUM_JOINTS];
        p[NECK] = [0.0, 0.0, 1.5];
        // Each bone its own direction; parents placed before children.
        for _ in 0..4 {
            for (k, b) in BONES.iter().enumerate().filter(|(_, b)| b.name != "pelvis") {
                if !p[b.a][0].is_nan() && p[b.b][0].is_nan() {
                    let t = k as f32;
                    let dir = [t.sin() * 0.6, t.cos() * 0.6, -0.8 + 0.1 * (t % 3.0)];
                    let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
                    p[b.b] = std::array::from_fn(|i| p[b.a][i] + dir[i] / n * len[k] as f32);
                }
            }
        }
        p
    }

    fn person(frames: usize, len: impl Fn(usize) -> [f64; NUM_BONES]) -> (Vec<PersonFrame>, Vec<[f32; 3]>) {
        let pfs = (0..frames).map(|frame| PersonFrame { person: 0, frame, views: Vec::new() }).collect();
        (pfs, (0..frames).flat_map(|f| pose(&len(f))).collect())
    }

    const TYPICAL: [f64; NUM_BONES] = [0.42, 0.42, 0.41, 0.41, 0.25, 0.25, 0.31, 0.31, 0.51, 0.51, 0.19, 0.19, 0.2, 0.22];

    #[test]
    fn lengths_are_robust_medians_pooled_and_bounded() {
        let frames = 30;
        // Gross outliers on a few frames: the median keeps the length.
        let (pfs, points) = person(frames, |f| {
            let mut l = TYPICAL;
            if f < 5 {
                l[0] = 1.5;
            }
            l
        });
        let all = vec![true; points.len()];
        let l = lengths(&pfs, 1, &points, &all);
        assert_eq!(l.len(), NUM_BONES);
        assert!((l[0] as f64 - 0.42).abs() < 1e-4, "{}", l[0]);
        // Left and right drawn together: 0.40 and 0.44 on 30 frames each.
        let (pfs, points) = person(frames, |_| {
            let mut l = TYPICAL;
            (l[0], l[1]) = (0.40, 0.44);
            l
        });
        let l = lengths(&pfs, 1, &points, &all);
        let (r, left) = (l[0] as f64, l[1] as f64);
        assert!(r > 0.40 && r < 0.42 && left > 0.42 && left < 0.44 && (r + left - 0.84).abs() < 1e-4, "{r} {left}");
        // A bone seen on too few frames takes its mirror's length; one never seen, its share of
        // the stature the others give.
        let mut reliable = all.clone();
        for f in 3..frames {
            reliable[f * NUM_JOINTS + L_ANKLE] = false;
        }
        for f in 0..frames {
            reliable[f * NUM_JOINTS + HEAD_TOP] = false;
        }
        let l = lengths(&pfs, 1, &points, &reliable);
        assert!((l[1] as f64 - 0.40).abs() < 1e-4, "{}", l[1]);
        // Measured wrongly on 5 of 60 frames (more than MIN_FRAMES, less than MIN_FRAME_SHARE):
        // the mirror's length, not the 5 frames' median.
        let (pfs, points) = person(60, |f| {
            let mut l = TYPICAL;
            if f < 5 {
                l[1] = 0.25;
            }
            l
        });
        let mut reliable = vec![true; points.len()];
        for f in 5..60 {
            reliable[f * NUM_JOINTS + L_ANKLE] = false;
        }
        let l = lengths(&pfs, 1, &points, &reliable);
        assert!((l[1] as f64 - 0.42).abs() < 1e-4, "shin seen on 5 of 60 frames: {}", l[1]);
        assert!(l[13] > 0.18 && l[13] < 0.26, "head link {}", l[13]);
        // A length the rest of the body contradicts is held within PRIOR_BAND of its prior.
        let (pfs, points) = person(frames, |_| {
            let mut l = TYPICAL;
            (l[4], l[5]) = (1.2, 1.2);
            l
        });
        let l = lengths(&pfs, 1, &points, &all);
        assert!(l[4] < 0.5 && (l[4] - l[5]).abs() < 1e-6, "forearm {}", l[4]);
        // A person no frame measures: STATURE_M's shares.
        let l = lengths(&pfs, 1, &points, &vec![false; points.len()]);
        assert!((l[2] as f64 - 0.245 * STATURE_M).abs() < 1e-4);
    }
}
