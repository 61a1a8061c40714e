//! The 14-joint body model in Campus/Shelf order, its limbs and its left/right pairs.

pub const NUM_JOINTS: usize = 14;

pub const R_ANKLE: usize = 0;
pub const R_KNEE: usize = 1;
pub const R_HIP: usize = 2;
pub const L_HIP: usize = 3;
pub const L_KNEE: usize = 4;
pub const L_ANKLE: usize = 5;
pub const R_WRIST: usize = 6;
pub const R_ELBOW: usize = 7;
pub const R_SHOULDER: usize = 8;
pub const L_SHOULDER: usize = 9;
pub const L_ELBOW: usize = 10;
pub const L_WRIST: usize = 11;
pub const NECK: usize = 12;
pub const HEAD_TOP: usize = 13;

pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "r_ankle",
    "r_knee",
    "r_hip",
    "l_hip",
    "l_knee",
    "l_ankle",
    "r_wrist",
    "r_elbow",
    "r_shoulder",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "bottom_head",
    "top_head",
];

/// Left/right pairs joined by a collision factor: ankles, knees, hips, wrists, elbows, shoulders.
/// Each pair is (right joint, left joint).
pub const LR_PAIRS: [(usize, usize); 6] = [
    (R_ANKLE, L_ANKLE),
    (R_KNEE, L_KNEE),
    (R_HIP, L_HIP),
    (R_WRIST, L_WRIST),
    (R_ELBOW, L_ELBOW),
    (R_SHOULDER, L_SHOULDER),
];

/// The joint on the other side of the body (itself for neck and head top).
pub fn mirror(joint: usize) -> usize {
    for &(r, l) in &LR_PAIRS {
        if joint == r {
            return l;
        }
        if joint == l {
            return r;
        }
    }
    joint
}

/// Bones drawn in overlays (the 9 PCP limbs plus the connections that close the skeleton).
pub const BONES: [(usize, usize); 13] = [
    (R_ANKLE, R_KNEE),
    (R_KNEE, R_HIP),
    (L_HIP, L_KNEE),
    (L_KNEE, L_ANKLE),
    (R_WRIST, R_ELBOW),
    (R_ELBOW, R_SHOULDER),
    (L_SHOULDER, L_ELBOW),
    (L_ELBOW, L_WRIST),
    (NECK, HEAD_TOP),
    (R_HIP, L_HIP),
    (R_SHOULDER, L_SHOULDER),
    (R_HIP, R_SHOULDER),
    (L_HIP, L_SHOULDER),
];

/// Limb groups of the paper's Table I.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PartGroup {
    Head,
    Torso,
    UpperArm,
    Forearm,
    Thigh,
    Shin,
}

impl PartGroup {
    pub const ALL: [PartGroup; 6] = [
        PartGroup::Head,
        PartGroup::Torso,
        PartGroup::UpperArm,
        PartGroup::Forearm,
        PartGroup::Thigh,
        PartGroup::Shin,
    ];
    pub fn name(self) -> &'static str {
        match self {
            PartGroup::Head => "head",
            PartGroup::Torso => "torso",
            PartGroup::UpperArm => "upper_arm",
            PartGroup::Forearm => "forearm",
            PartGroup::Thigh => "thigh",
            PartGroup::Shin => "shin",
        }
    }
}

/// An endpoint of a PCP part: a joint, or the mid-hip point (mean of the two hips).
#[derive(Clone, Copy, Debug)]
pub enum Endpoint {
    Joint(usize),
    MidHip,
}

/// The 10 PCP parts as VoxelPose scores them: 9 limbs plus the torso (mid-hip -> bottom head).
pub const PCP_PARTS: [(Endpoint, Endpoint, PartGroup); 10] = {
    use Endpoint::*;
    use PartGroup::*;
    [
        (Joint(R_ANKLE), Joint(R_KNEE), Shin),
        (Joint(R_KNEE), Joint(R_HIP), Thigh),
        (Joint(L_HIP), Joint(L_KNEE), Thigh),
        (Joint(L_KNEE), Joint(L_ANKLE), Shin),
        (Joint(R_WRIST), Joint(R_ELBOW), Forearm),
        (Joint(R_ELBOW), Joint(R_SHOULDER), UpperArm),
        (Joint(L_SHOULDER), Joint(L_ELBOW), UpperArm),
        (Joint(L_ELBOW), Joint(L_WRIST), Forearm),
        (Joint(NECK), Joint(HEAD_TOP), Head),
        (MidHip, Joint(NECK), Torso),
    ]
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_is_an_involution_that_swaps_sides() {
        for j in 0..NUM_JOINTS {
            assert_eq!(mirror(mirror(j)), j);
            let (a, b) = (JOINT_NAMES[j], JOINT_NAMES[mirror(j)]);
            if a.starts_with("r_") {
                assert_eq!(b, a.replacen("r_", "l_", 1));
            }
        }
        assert_eq!(mirror(NECK), NECK);
    }
}
