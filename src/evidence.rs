//! Which views saw each joint of each person-frame: the views whose 2D detection of the person
//! holds the joint with a score of at least `motion::MIN_EVIDENCE_SCORE`. A heat map holds
//! every person's peaks, so a view whose detection of this person lacks the joint has, near
//! it, at most another person's joint or a spurious peak: that view is left out of the joint's
//! data term and hypotheses, and does not count as having seen it (measured: docs/DESIGN.md).

use crate::associate::PersonFrame;
use crate::body::NUM_JOINTS;
use crate::camera::triangulate;
use crate::scene::Scene;
use glam::{DVec2, DVec3};
use rayon::prelude::*;

/// Per variable (pf * NUM_JOINTS + joint): the views that saw it (bit c for camera c) and,
/// where two or more did, where their rays meet.
pub struct JointViews {
    pub cameras: Vec<u32>,
    pub points: Vec<Option<DVec3>>,
}

impl JointViews {
    /// How many views saw variable `v`.
    pub fn count(&self, v: usize) -> usize {
        self.cameras[v].count_ones() as usize
    }
}

pub fn joint_views(scene: &Scene, pfs: &[PersonFrame]) -> JointViews {
    let min_score = crate::motion::MIN_EVIDENCE_SCORE;
    let (cameras, points) = pfs
        .par_iter()
        .flat_map_iter(|pf| {
            (0..NUM_JOINTS).map(move |j| {
                let (mut mask, mut rays) = (0u32, Vec::new());
                for (c, d) in pf.views_with(scene, j, min_score) {
                    mask |= 1 << c;
                    rays.push(scene.cameras[c].ray(DVec2::new(d.joints[j][0] as f64, d.joints[j][1] as f64)));
                }
                (mask, if rays.len() >= 2 { triangulate(&rays) } else { None::<DVec3> })
            })
        })
        .unzip();
    JointViews { cameras, points }
}
