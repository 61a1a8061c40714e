//! Which views saw each joint of each person-frame: the views whose 2D detection of the person
//! holds the joint with a score of at least `MIN_EVIDENCE_SCORE`. A heat map holds
//! every person's peaks, so a view whose detection of this person lacks the joint has, near
//! it, at most another person's joint or a spurious peak: that view is left out of the joint's
//! data term and hypotheses, and does not count as having seen it (measured: docs/DESIGN.md).

use crate::associate::PersonFrame;
use crate::model::body::NUM_JOINTS;
use crate::model::camera::triangulate;
use crate::input::scene::Scene;
use glam::{DVec2, DVec3};
use rayon::prelude::*;

/// A detected joint with a score below this is not evidence: not in a joint's views (here),
/// its hypotheses or data term, the reprojection error or the exports' evidence columns; the
/// keypoint readers keep such joints out of the detections too.
pub const MIN_EVIDENCE_SCORE: f32 = 0.3;

/// Per variable (pf * NUM_JOINTS + joint): the views that saw it (bit c for camera c) and,
/// where two or more did, where their rays meet.
#[derive(Clone)]
pub struct JointViews {
    pub cameras: Vec<u32>,
    pub points: Vec<Option<DVec3>>,
}

impl JointViews {
    /// How many views saw variable `v`.
    pub fn count(&self, v: usize) -> usize {
        self.cameras[v].count_ones() as usize
    }

    /// Variable `v` loses its views: a check found them on something else.
    pub fn clear(&mut self, v: usize) {
        (self.cameras[v], self.points[v]) = (0, None);
    }

    /// Each person's bone lengths (`skeleton::lengths`) from the joints two or more views
    /// triangulated.
    pub fn bone_lengths(&self, pfs: &[PersonFrame]) -> Vec<f32> {
        let people = pfs.iter().map(|p| p.person + 1).max().unwrap_or(0);
        let placed: Vec<[f32; 3]> = self.points.iter().map(|p| p.map_or([0.0; 3], |p| p.as_vec3().to_array())).collect();
        crate::model::skeleton::lengths(pfs, people, &placed, &self.points.iter().map(Option::is_some).collect::<Vec<_>>())
    }
}

/// The camera and ray of each view of `pf` whose detection holds joint `j`
/// (`MIN_EVIDENCE_SCORE`).
fn view_rays<'a>(scene: &'a Scene, pf: &'a PersonFrame, j: usize) -> impl Iterator<Item = (usize, crate::model::camera::Ray)> + 'a {
    pf.views_with(scene, j, crate::evidence::MIN_EVIDENCE_SCORE).map(move |(c, d)| (c, scene.cameras[c].ray(DVec2::new(d.joints[j][0] as f64, d.joints[j][1] as f64))))
}

/// The rays of joint `j` of `pf` from the views `views` still counts for variable `v` (a check
/// may have cleared some).
pub(crate) fn counted_rays(scene: &Scene, pf: &PersonFrame, views: &JointViews, v: usize, j: usize) -> Vec<crate::model::camera::Ray> {
    view_rays(scene, pf, j).filter(|&(c, _)| views.cameras[v] & (1 << c) != 0).map(|(_, ray)| ray).collect()
}

/// Variable `v` (joint `j` of `pf`) is still counted by exactly two views whose rays pass at
/// least `CLEAR_RAY_DISTANCE_M` apart: one of them is on something else.
fn two_views_disagree(scene: &Scene, pf: &PersonFrame, views: &JointViews, v: usize, j: usize) -> bool {
    matches!(counted_rays(scene, pf, views, v, j)[..], [a, b] if crate::model::camera::ray_distance(&a, &b) >= CLEAR_RAY_DISTANCE_M)
}

pub fn joint_views(scene: &Scene, pfs: &[PersonFrame]) -> JointViews {
    let (cameras, points) = pfs
        .par_iter()
        .flat_map_iter(|pf| {
            (0..NUM_JOINTS).map(move |j| {
                let (mut mask, mut rays) = (0u32, Vec::new());
                for (c, ray) in view_rays(scene, pf, j) {
                    mask |= 1 << c;
                    rays.push(ray);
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
pub fn drop_empty_views(views: &mut JointViews, scene: &Scene, pfs: &[PersonFrame], first: usize, heat: &crate::model::heatmap::HeatMaps, f0: usize, dropped: &mut [usize], seen: &mut [usize]) {
    let min_score = crate::evidence::MIN_EVIDENCE_SCORE;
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

/// A limb bone whose two joints' triangulation is outside [BONE_BAND_LO, BONE_BAND_HI] times
/// the person's length of it is wrong at one end (`check_bones`).
pub const BONE_BAND_LO: f64 = 0.6;
pub const BONE_BAND_HI: f64 = 1.5;
/// A blamed joint that two views saw is cleared where their rays pass at least this far
/// apart: one of them is on something else (where they meet, both saw the same point).
const CLEAR_RAY_DISTANCE_M: f64 = 0.05;

/// The skeleton's check on the evidence: per person, bone lengths from the joints two or more
/// views triangulated (`skeleton::lengths`); in each person-frame, a limb bone far off its
/// length (`BONE_BAND_LO`..`BONE_BAND_HI`) blames the end that its other bones support less
/// (the distal one on a tie), and a two-view joint whose only fitting bones lead to blamed
/// joints is blamed with them (a neighbour's knee and ankle). A blamed joint that two views saw
/// and whose rays pass `CLEAR_RAY_DISTANCE_M` apart loses both views: it is left to the priors
/// (`hypotheses::predict`, the limb and temporal factors), where its data term would place it
/// on what one of the views saw instead (on the Panoptic clip, a man's knee on his
/// neighbour's, thighs of 0.15 m against 0.38). Returns the number of joints cleared. Joints
/// seen by three or more views are left to the hypotheses' camera pairs, which hold a pair
/// without the wrong view (leaving one view out here was measured: worse on Campus, no gain on
/// Panoptic).
pub fn check_bones(scene: &Scene, pfs: &[PersonFrame], views: &mut JointViews) -> usize {
    use crate::model::skeleton::{BONES, BoneKind, NUM_BONES};
    let lengths = views.bone_lengths(pfs);
    let fits = |r: f64| (BONE_BAND_LO..=BONE_BAND_HI).contains(&r);
    let mut cleared = 0;
    for (i, pf) in pfs.iter().enumerate() {
        let len = &lengths[pf.person * NUM_BONES..(pf.person + 1) * NUM_BONES];
        let point = |j: usize| views.points[i * NUM_JOINTS + j];
        // Bone k's triangulated length over the person's, where both its joints are placed.
        let ratio = |k: usize| Some((point(BONES[k].a)? - point(BONES[k].b)?).length() / len[k] as f64);
        let incident = |j: usize| (0..NUM_BONES).filter(move |&k| BONES[k].a == j || BONES[k].b == j);
        let other_end = |k: usize, j: usize| if BONES[k].a == j { BONES[k].b } else { BONES[k].a };
        let mut blamed = [false; NUM_JOINTS];
        for (k, b) in BONES.iter().enumerate().filter(|(_, b)| b.kind == BoneKind::Limb) {
            if ratio(k).is_none_or(fits) {
                continue;
            }
            let support = |j: usize| incident(j).filter(|&o| o != k && ratio(o).is_some_and(fits)).count();
            let (sa, sb) = (support(b.a), support(b.b));
            let distal = if crate::model::skeleton::parent(b.b) == Some(b.a) { b.b } else { b.a };
            blamed[if sa > sb { b.b } else if sb > sa { b.a } else { distal }] = true;
        }
        loop {
            let follows = (0..NUM_JOINTS).filter(|&j| !blamed[j] && views.count(i * NUM_JOINTS + j) == 2).find(|&j| {
                let fitting: Vec<usize> = incident(j).filter(|&k| ratio(k).is_some_and(fits)).map(|k| other_end(k, j)).collect();
                !fitting.is_empty() && fitting.iter().all(|&o| blamed[o])
            });
            match follows {
                Some(j) => blamed[j] = true,
                None => break,
            }
        }
        for j in (0..NUM_JOINTS).filter(|&j| blamed[j]) {
            let v = i * NUM_JOINTS + j;
            if two_views_disagree(scene, pf, views, v, j) {
                views.clear(v);
                cleared += 1;
            }
        }
    }
    cleared
}

/// Below this score both of a joint's two views are weak (`check_weak_pairs`).
pub const WEAK_SCORE: f32 = 0.4;

/// Two weak views that disagree place nothing: a joint exactly two views saw, both with a
/// score below `WEAK_SCORE`, whose rays pass at least `CLEAR_RAY_DISTANCE_M` apart (one of them
/// is on something else, and neither is sure) loses both views and is left to the priors, as
/// `check_bones` clears a blamed joint. Its triangulation is a point neither view saw, and the
/// joint's hypotheses, drawn from those two views alone, held nothing else: on Panoptic a
/// wrist with scores 0.30 and 0.38, its rays 8 cm apart, beside an elbow one view saw, made a
/// forearm of 0.40 m against 0.22. Runs before the other checks, so that they measure bones on
/// joints that are placed. Returns the number of joints cleared.
pub fn check_weak_pairs(scene: &Scene, pfs: &[PersonFrame], views: &mut JointViews) -> usize {
    let mut cleared = 0;
    for (i, pf) in pfs.iter().enumerate() {
        for j in 0..NUM_JOINTS {
            let v = i * NUM_JOINTS + j;
            if views.count(v) != 2 {
                continue;
            }
            let weak = pf.views_with(scene, j, MIN_EVIDENCE_SCORE).filter(|(c, _)| views.cameras[v] & (1 << c) != 0).all(|(_, d)| d.joints[j][2] < WEAK_SCORE);
            if weak && two_views_disagree(scene, pf, views, v, j) {
                views.clear(v);
                cleared += 1;
            }
        }
    }
    cleared
}

/// A hand or foot further from its shoulder or hip than `REACH_MARGIN` times the two bones
/// between them (upper arm and forearm, thigh and shank) is on something else (`check_reach`).
pub const REACH_MARGIN: f64 = 1.25;

/// The limbs' reach on the evidence: where the shoulder (hip) is triangulated, a wrist (ankle)
/// that one or two views saw, placed further from it than `REACH_MARGIN` times the person's
/// upper arm plus forearm (thigh plus shank), or whose one view's ray passes that far from it,
/// is not this person's hand (foot) whether or not the two views agree (both on a neighbour's
/// hand): its views are cleared, as `check_bones` clears a blamed joint. The bone check needs
/// the elbow (knee) placed to see a wrong wrist; an elbow one view saw leaves it unchecked, and
/// the data term then stretched the forearm to what the views saw (Panoptic, a man at the table:
/// 0.51 m against 0.22, the wrist 0.69 m from his shoulder). Three or more views are left to the
/// hypotheses' camera pairs, as in `check_bones` (clearing them lost a right wrist on Panoptic).
/// The same holds bone by bone for any limb joint one view saw next to a placed one (an elbow
/// beside its shoulder or wrist, a wrist beside its elbow): the view's ray passes through the
/// true joint, one bone from the neighbour, so a ray passing further than `REACH_MARGIN` times
/// that bone from it is on something else (Panoptic, a knee whose one view's ray passed 0.59 m
/// from the hip with a 0.42 m thigh: the thigh 0.66 m). Returns the number of joints cleared.
pub fn check_reach(scene: &Scene, pfs: &[PersonFrame], views: &mut JointViews) -> usize {
    use crate::model::body::*;
    use crate::model::skeleton::{NUM_BONES, bone_between};
    const CHAINS: [(usize, usize, usize); 4] = [(R_SHOULDER, R_ELBOW, R_WRIST), (L_SHOULDER, L_ELBOW, L_WRIST), (R_HIP, R_KNEE, R_ANKLE), (L_HIP, L_KNEE, L_ANKLE)];
    let bone = |a: usize, b: usize| bone_between(a, b).expect("a limb's bone");
    let lengths = views.bone_lengths(pfs);
    let mut cleared = 0;
    for (i, pf) in pfs.iter().enumerate() {
        let len = &lengths[pf.person * NUM_BONES..(pf.person + 1) * NUM_BONES];
        for &(root, mid, end) in &CHAINS {
            let v = i * NUM_JOINTS + end;
            if let Some(r) = views.points[i * NUM_JOINTS + root]
                && views.count(v) <= 2
            {
                let reach = REACH_MARGIN * (len[bone(root, mid)] + len[bone(mid, end)]) as f64;
                let distance = match (views.points[v], &counted_rays(scene, pf, views, v, end)[..]) {
                    (Some(p), _) => Some((p - r).length()),
                    (None, [ray]) => Some(ray.distance_to(r)),
                    _ => None,
                };
                if distance.is_some_and(|d| d > reach) {
                    views.clear(v);
                    cleared += 1;
                }
            }
            // Bone by bone, a joint one view saw next to a placed one. (Two views are left to
            // `check_bones`: dropping each view whose ray passes that far moved a forearm on
            // Panoptic from 1.78x to 1.84x its median.)
            for (a, b) in [(root, mid), (mid, end)] {
                for (placed, one) in [(a, b), (b, a)] {
                    let Some(p) = views.points[i * NUM_JOINTS + placed] else { continue };
                    let v = i * NUM_JOINTS + one;
                    if let [ray] = counted_rays(scene, pf, views, v, one)[..]
                        && ray.distance_to(p) > REACH_MARGIN * len[bone(a, b)] as f64
                    {
                        views.clear(v);
                        cleared += 1;
                    }
                }
            }
        }
    }
    cleared
}

/// The floor's check (`check_floor`): the level of the ankles is this quantile of the heights
/// of the ankles three or more views placed, where there are at least `FLOOR_MIN_ANKLES`; a
/// joint one or two views placed more than `FLOOR_MARGIN_M` below that level is below the floor.
const FLOOR_QUANTILE: f64 = 0.25;
const FLOOR_MIN_ANKLES: usize = 20;
pub const FLOOR_MARGIN_M: f64 = 0.12;

/// Nothing of a person is below the floor: a joint that one or two views triangulated more than
/// `FLOOR_MARGIN_M` below the level of the well-seen ankles, along the floor's normal `up`, is
/// not this person's (two views agreeing on a point under the table) and loses its views, as
/// `check_bones` clears a blamed joint. A quantile, not the lowest ankles, so that a wrong
/// ankle among them does not lower the floor; `up` the fitted floor's normal, not the axis it
/// snaps to, since 3 degrees off over a 3 m table is 16 cm of height. Returns the number of
/// joints cleared.
pub fn check_floor(pfs: &[PersonFrame], views: &mut JointViews, up: DVec3) -> usize {
    use crate::model::body::{L_ANKLE, R_ANKLE};
    let mut heights: Vec<f64> = (0..pfs.len())
        .flat_map(|i| [R_ANKLE, L_ANKLE].map(|a| i * NUM_JOINTS + a))
        .filter(|&v| views.count(v) >= 3)
        .filter_map(|v| views.points[v].map(|p| p.dot(up)))
        .collect();
    if heights.len() < FLOOR_MIN_ANKLES {
        return 0;
    }
    heights.sort_by(f64::total_cmp);
    let floor = heights[(FLOOR_QUANTILE * (heights.len() - 1) as f64) as usize] - FLOOR_MARGIN_M;
    let mut cleared = 0;
    for v in 0..views.points.len() {
        if views.count(v) <= 2 && views.points[v].is_some_and(|p| p.dot(up) < floor) {
            views.clear(v);
            cleared += 1;
        }
    }
    cleared
}
