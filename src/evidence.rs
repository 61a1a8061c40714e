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
    let views = JointViews { cameras, points };
    warn_cameras_seeing_nothing(scene, &views);
    views
}

/// A camera in front of which (and inside whose image) almost none of the points the views
/// triangulate lie, while the other cameras see most of them, faces away from the scene or
/// stands elsewhere (a camera-to-world pose read as world-to-camera, an axis flipped, another
/// rig's camera): said once, naming it. Its detections then join no one (the association
/// matches rays), so this is the hint before the reprojection error.
fn warn_cameras_seeing_nothing(scene: &Scene, views: &JointViews) {
    let points: Vec<DVec3> = views.points.iter().flatten().copied().step_by(7).collect();
    if points.len() < 10 || scene.cameras.len() < 3 {
        return;
    }
    let seen: Vec<f64> = scene
        .cameras
        .iter()
        .map(|cam| points.iter().filter(|&&x| cam.project(x).is_some_and(|p| cam.in_image(p))).count() as f64 / points.len() as f64)
        .collect();
    for (c, &f) in seen.iter().enumerate() {
        let others = seen.iter().enumerate().filter(|&(k, _)| k != c).map(|(_, &s)| s).fold(f64::INFINITY, f64::min);
        if f < 0.1 && others >= 0.5 {
            log::warn!(
                "camera {}: {:.0}% of the points the other cameras triangulate lie in front of it and inside its image (the others see {:.0}% or more): is its pose inverted (camera-to-world read as world-to-camera), an axis flipped, or another rig's?",
                scene.cameras[c].name,
                100.0 * f,
                100.0 * others
            );
        }
    }
}

/// A view of a joint whose map holds less than this (of a peak's 1) around the detection is
/// left out: maps the network (or a user's file) left empty there say nothing of the joint, and
/// counted as a view they would give a guess the confidence of a seen joint.
pub const EMPTY_MAP: f32 = 0.05;

/// For maps that are evidence of their own (decoded files, a scene folder's maps; not those
/// rendered from the same keypoints), drops from `views` each view whose map of the joint is
/// below `EMPTY_MAP` within a cell of the detection. `heat` holds frames from `f0`; `pfs` and
/// `first` (the index of `pfs[0]`) the person-frames it covers. Adds to `dropped` and `seen`
/// (per camera) the views dropped and looked at.
pub fn drop_empty_views(views: &mut JointViews, scene: &Scene, pfs: &[PersonFrame], first: usize, heat: &crate::heatmap::HeatMaps, f0: usize, dropped: &mut [usize], seen: &mut [usize]) {
    let min_score = crate::motion::MIN_EVIDENCE_SCORE;
    for (i, pf) in pfs.iter().enumerate() {
        for j in 0..NUM_JOINTS {
            let v = (first + i) * NUM_JOINTS + j;
            for (c, d) in pf.views_with(scene, j, min_score) {
                let l = heat.layouts[c];
                let map = heat.map(pf.frame - f0, c, j);
                let (x, y) = ((d.joints[j][0] / l.scale).floor() as i64, (d.joints[j][1] / l.scale).floor() as i64);
                let near = (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (x + dx, y + dy)));
                let most = near.filter(|&(u, w)| u >= 0 && w >= 0 && u < l.width as i64 && w < l.height as i64).map(|(u, w)| map[(w * l.width as i64 + u) as usize]).fold(0.0f32, f32::max);
                seen[c] += 1;
                if most < EMPTY_MAP {
                    views.cameras[v] &= !(1 << c);
                    dropped[c] += 1;
                }
            }
        }
    }
}
