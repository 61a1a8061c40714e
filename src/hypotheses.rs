//! The state space: M candidate 3D points per (person, frame, joint), triangulated from
//! heat-map samples drawn in camera subsets (paper III.B).
//!
//! Subsets: with C cameras seeing the person, the cameras are ranked by the joint's strongest
//! heat-map value inside the person's region (ties by index) and the subsets are all pairs of
//! the best `max_pair_cameras` (4 by default) plus, for C >= 3, the set of all C cameras. C = 2
//! gives one subset of M samples and C = 3 the paper's three pairs and one triple of M/4 each;
//! C = 5 gives 6 pairs and the full set, not the 26 subsets of size >= 2, so the work per
//! variable stays bounded and every subset keeps enough samples to matter.
//!
//! The first hypothesis of each subset triangulates its cameras' heat-map modes (refined
//! between cells) instead of samples: without it every candidate carries the sampling noise of
//! the heat maps (a peak's width, 12 px on HD video), which no choice among them removes. On
//! the Pose2Sim demo it halves the jitter (10.8 vs 19.6 mm before the local mean of
//! `bp/cpu/argmax.rs`); on the synthetic scene MPJPE 30.3 vs 33.7 mm with the local mean.
//!
//! Whose peaks: the maps hold every person's peaks of a joint. A view is sampled without the
//! cells around other people's keypoints of the joint (`OWN_REACH`), a joint that one view saw
//! only on that view's rays (`RayDraw`), and a joint seen by none near where it was placed
//! before and after, else around its parent (`predict`): otherwise a neighbour's knee, seen
//! beside this person's in two views, triangulates as well as the person's own and the limbs
//! follow it (docs/DESIGN.md has the figures).

use crate::model::body::NUM_JOINTS;
use crate::associate::PersonFrame;
use crate::model::camera::{Ray, triangulate};
use crate::evidence::JointViews;
use crate::model::heatmap::{HeatMaps, MapLayout, RegionPmf};
use crate::rng;
use crate::input::scene::Scene;
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HypConfig {
    /// M, hypotheses per variable; a multiple of 8 (the BP kernels sum in 8 lanes).
    pub m: usize,
    pub seed: u64,
    /// The person's 2D box is enlarged by this fraction of its larger side on every side.
    pub region_margin: f32,
    pub max_pair_cameras: usize,
}

impl Default for HypConfig {
    fn default() -> Self {
        HypConfig { m: 64, seed: 0, region_margin: 0.15, max_pair_cameras: 4 }
    }
}

/// Camera subsets (as indices into `ranked`, best first).
fn subsets(ranked: usize, max_pair: usize) -> Vec<Vec<usize>> {
    let k = ranked.min(max_pair);
    let mut out = Vec::new();
    for a in 0..k {
        for b in a + 1..k {
            out.push(vec![a, b]);
        }
    }
    if ranked >= 3 {
        out.push((0..ranked).collect());
    }
    out
}

fn region(scene: &Scene, f: usize, cam: usize, det: usize, margin: f32) -> [f32; 4] {
    let d = &scene.detections[cam][f][det];
    let b = d.bbox().unwrap_or([0.0, 0.0, scene.cameras[cam].width as f32, scene.cameras[cam].height as f32]);
    let m = margin * (b[2] - b[0]).max(b[3] - b[1]) + 2.0 * scene.layouts[cam].scale;
    [b[0] - m, b[1] - m, b[2] + m, b[3] + m]
}

/// Where a joint that fewer than two views detected is expected, and how far from there it may
/// be (`predict`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Predicted {
    pub centre: DVec3,
    pub spread_m: f64,
    /// Where the joint's parent is placed and the bone's length, where known: a joint no view
    /// saw has every other hypothesis drawn around `centre` put on that sphere (all of them
    /// when `around_parent`), where the limb factor can take it.
    pub bone: Option<(DVec3, f64)>,
    /// No frame near enough placed the joint: `centre` is the parent.
    pub around_parent: bool,
}

/// The spread of a prediction: `SPREAD_M` plus `SPREAD_M_PER_S` per second to the nearest frame
/// that placed the joint (walking speed), at most `MAX_SPREAD_M`; none beyond `MAX_GAP_S`.
const SPREAD_M: f64 = 0.03;
const SPREAD_M_PER_S: f64 = 1.0;
const MAX_SPREAD_M: f64 = 0.4;
const MAX_GAP_S: f64 = 2.0;
/// Frames that placed the joint on each side of a gap whose median stands for that side (a
/// single triangulation can be a gross error: two views, one of them wrong).
const SIDE_ANCHORS: usize = 3;
/// Where no frame near enough placed the joint, its hypotheses are drawn this far around its
/// parent (a bone's length): somewhere the limb factor can put it.
const PARENT_SPREAD_M: f64 = 0.2;

/// The median frame and the per-coordinate median position of `side`.
fn median_of(side: &[(usize, DVec3)]) -> (f64, DVec3) {
    let med = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
    };
    let frame = med(side.iter().map(|s| s.0 as f64).collect());
    (frame, DVec3::new(med(side.iter().map(|s| s.1.x).collect()), med(side.iter().map(|s| s.1.y).collect()), med(side.iter().map(|s| s.1.z).collect())))
}

/// For each variable (pf * NUM_JOINTS + joint) that fewer than two views detected, where to look
/// for it: the joint triangulated from the person's own 2D detections in the frames before and
/// after where two or more views detected it (the median of the nearest `SIDE_ANCHORS` on each
/// side), interpolated in time (or the nearer side, at a clip's end); as an offset from its
/// parent joint (`skeleton::parent`) where that is placed, so that a hidden wrist follows its
/// elbow, the offset at the person's length of the bone (`skeleton::lengths` over the
/// triangulated joints); with no such frame within `MAX_GAP_S`, around the parent itself.
/// The parent is placed where two views triangulated it in the frame, else where it was
/// predicted itself if no view saw it, or if no view saw the joint (a hidden wrist beyond an
/// elbow one view saw: the elbow's depth is not known, its prediction, moved onto the view's
/// ray, is the best guess).
/// Its hypotheses are drawn around there too, so that the skeleton and temporal
/// terms have somewhere plausible to put a joint the data term cannot place.
pub fn predict(scene: &Scene, pfs: &[PersonFrame], views: &JointViews) -> Vec<Option<Predicted>> {
    use crate::model::skeleton::NUM_BONES;
    let anchors = &views.points;
    // Per person, its person-frames in frame order.
    let mut by_person: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (i, pf) in pfs.iter().enumerate() {
        by_person.entry(pf.person).or_default().push(i);
    }
    let lengths = views.bone_lengths(pfs);
    let max_gap = (MAX_GAP_S * scene.fps as f64).round() as usize;
    let mut out: Vec<Option<Predicted>> = vec![None; anchors.len()];
    // Parents before their children, so that a joint can follow a parent that was predicted.
    let depth = |mut j: usize| {
        let mut d = 0;
        while let Some(q) = crate::model::skeleton::parent(j) {
            (j, d) = (q, d + 1);
        }
        d
    };
    let mut order: Vec<usize> = (0..NUM_JOINTS).collect();
    order.sort_by_key(|&j| (depth(j), j));
    // A parent one view saw lies on that view's ray, wherever its prediction put it: a child
    // that follows it starts from the ray's point nearest the prediction (off the ray, a hidden
    // ankle's sphere stood around a knee the knee's own view could not reach, and the shank's
    // factor then dragged the knee along its ray: Panoptic, a thigh of 0.64 m against 0.38).
    let on_single_ray = |i: usize, q: usize, centre: DVec3| match crate::evidence::counted_rays(scene, &pfs[i], views, i * NUM_JOINTS + q, q)[..] {
        [ray] => ray.origin + ray.dir * (centre - ray.origin).dot(ray.dir).max(0.0),
        _ => centre,
    };
    for list in by_person.values_mut() {
        list.sort_by_key(|&i| pfs[i].frame);
        for &j in &order {
            // Where the joint's parent (towards the torso) is placed in the same frame, the
            // joint moves with it: what is interpolated is the offset from the parent. Else the
            // joint's own position.
            let parent = crate::model::skeleton::parent(j);
            // The bone to the parent (every parent link is one of `BONES`).
            let parent_bone = parent.and_then(|q| crate::model::skeleton::bone_between(q, j));
            let at = |i: usize, j: usize| anchors[i * NUM_JOINTS + j];
            let own: Vec<(usize, DVec3)> = list.iter().filter_map(|&i| at(i, j).map(|p| (pfs[i].frame, p))).collect();
            let relative: Vec<(usize, DVec3)> = parent.map_or(Vec::new(), |q| list.iter().filter_map(|&i| Some((pfs[i].frame, at(i, j)? - at(i, q)?))).collect());
            for &i in list.iter().filter(|&&i| at(i, j).is_none()) {
                let f = pfs[i].frame;
                let unseen = |j: usize| views.count(i * NUM_JOINTS + j) == 0;
                // The parent, placed, and the bone's length.
                let bone = parent.and_then(|q| {
                    let placed = at(i, q).or_else(|| out[i * NUM_JOINTS + q].filter(|_| unseen(q) || unseen(j)).map(|p| on_single_ray(i, q, p.centre)))?;
                    Some((placed, lengths[pfs[i].person * NUM_BONES + parent_bone?] as f64))
                });
                let base = bone.filter(|_| !relative.is_empty());
                let placed = if base.is_some() { &relative } else { &own };
                let split = placed.partition_point(|&(g, _)| g < f);
                let near = |side: &[(usize, DVec3)]| (!side.is_empty()).then(|| median_of(side));
                let before = near(&placed[split.saturating_sub(SIDE_ANCHORS)..split]);
                let after = near(&placed[split..(split + SIDE_ANCHORS).min(placed.len())]);
                let (centre, gap) = match (before, after) {
                    (Some((fa, a)), Some((fb, b))) => (a.lerp(b, (f as f64 - fa) / (fb - fa)), (f as f64 - fa).min(fb - f as f64)),
                    (Some((fa, a)), None) => (a, f as f64 - fa),
                    (None, Some((fb, b))) => (b, fb - f as f64),
                    (None, None) => (DVec3::ZERO, f64::INFINITY),
                };
                out[i * NUM_JOINTS + j] = if gap <= max_gap as f64 {
                    let spread_m = (SPREAD_M + SPREAD_M_PER_S * gap / scene.fps as f64).min(MAX_SPREAD_M);
                    Some(match base {
                        // Interpolating between two offsets shortens them: the bone's length kept.
                        Some((b, l)) => Predicted { centre: b + centre.normalize_or(DVec3::Z) * l, spread_m, bone, around_parent: false },
                        None => Predicted { centre, spread_m, bone: None, around_parent: false },
                    })
                } else {
                    bone.map(|(b, _)| Predicted { centre: b, spread_m: PARENT_SPREAD_M, bone, around_parent: true })
                };
            }
        }
    }
    out
}

/// A keypoint's reach: this fraction of the person's region side (at least 3 map cells). A
/// joint one view saw is sampled within its keypoint's reach there (`own_window`); elsewhere
/// the cells within another person's keypoint of the joint's reach, and nearer it than this
/// person's own, are left out (`others_mask`): they hold that person's peak, which
/// triangulates as consistently as this person's own (a neighbour's knee beside this person's
/// in two views) and draws the limbs to it. The rest of the region stays, so that a second
/// mode no detection claims (the left ankle of a detector that called it the right) stays a
/// hypothesis for the collision and temporal terms.
const OWN_REACH: f32 = 0.1;
/// A joint one view saw is sampled on that view's rays, at depths within this far of where it
/// is expected (`RayDraw::reach_m`): triangulated against other views' maps it would land on
/// other people's joints.
const SINGLE_VIEW_DEPTH_M: f64 = 1.0;
/// With a prediction, the depths span this many of its spreads either side of it, at least
/// `MIN_RAY_REACH_M`: at 16 hypotheses, 8 draws over the person's 2 m would stand 25 cm apart.
const RAY_REACH_SPREADS: f64 = 3.0;
const MIN_RAY_REACH_M: f64 = 0.15;
/// No draw nearer the camera than this.
const MIN_RAY_DEPTH_M: f64 = 0.1;

/// A keypoint's reach in a region (`OWN_REACH`), image pixels.
fn reach_px(region: [f32; 4], cell: f32) -> f32 {
    (OWN_REACH * (region[2] - region[0]).max(region[3] - region[1])).max(3.0 * cell)
}

/// The part of a region that a detection's own keypoint `kp` owns (`OWN_REACH`).
fn own_window(region: [f32; 4], kp: [f32; 3], cell: f32) -> [f32; 4] {
    let h = reach_px(region, cell);
    [kp[0] - h, kp[1] - h, kp[0] + h, kp[1] + h]
}

/// The cells of detection `det`'s region in view `cam` that hold other people's peaks of joint
/// `j` (`OWN_REACH`): within reach of another detection's keypoint of it and nearer that than
/// `det`'s own (where `det` has one). A keypoint within 2 cells of the own one is the same peak
/// (a person detected twice) and masks nothing; one whose reach misses the region is not kept.
fn others_mask(scene: &Scene, f: usize, cam: usize, det: usize, j: usize, region: [f32; 4]) -> impl Fn([f32; 2]) -> bool {
    let min_score = crate::evidence::MIN_EVIDENCE_SCORE;
    let cell = scene.layouts[cam].scale;
    let reach = reach_px(region, cell);
    let dets = &scene.detections[cam][f];
    let own = Some(dets[det].joints[j]).filter(|k| k[2] >= min_score).map(|k| [k[0], k[1]]);
    let d2 = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let others: Vec<[f32; 2]> = dets
        .iter()
        .enumerate()
        .filter(|&(k, d)| k != det && d.joints[j][2] >= min_score)
        .map(|(_, d)| [d.joints[j][0], d.joints[j][1]])
        .filter(|&o| own.is_none_or(|k| d2(o, k) > (2.0 * cell).powi(2)))
        .filter(|&o| o[0] + reach > region[0] && o[0] - reach < region[2] && o[1] + reach > region[1] && o[1] - reach < region[3])
        .collect();
    let reach2 = reach * reach;
    move |x| others.iter().any(|&o| d2(x, o) < reach2 && own.is_none_or(|k| d2(x, o) < d2(x, k)))
}

/// Draws for a joint that one view saw: on the rays through its keypoint's window
/// (`own_window`), at depths stratified over `reach_m` either side of the point nearest
/// `around` (its prediction, else the person's centre); the first through the keypoint itself,
/// at that point.
struct RayDraw {
    cam: usize,
    kp: [f32; 3],
    region: [f32; 4],
    around: DVec3,
    reach_m: f64,
    person: usize,
    joint: usize,
    frame_abs: u64,
}

impl RayDraw {
    fn draw(&self, scene: &Scene, heat: &HeatMaps, hf: usize, seed: u64, out: &mut [[f32; 4]]) {
        let layout = heat.layouts[self.cam];
        let pmf = RegionPmf::new(heat.map(hf, self.cam, self.joint), layout, own_window(self.region, self.kp, layout.scale));
        let n = out.len();
        for (k, o) in out.iter_mut().enumerate() {
            let u = |w: u64| rng::uniform(seed, &[self.frame_abs, self.person as u64, self.joint as u64, k as u64, self.cam as u64, w, 0x5241_5953]);
            let (px, offset) = match &pmf {
                Some(p) if k > 0 => (p.sample(layout, u(0), u(1), u(2)), self.reach_m * (2.0 * ((k - 1) as f64 + u(3)) / (n - 1) as f64 - 1.0)),
                _ => ([self.kp[0] as f64, self.kp[1] as f64], 0.0),
            };
            let ray = scene.cameras[self.cam].ray(DVec2::new(px[0], px[1]));
            let t = (self.around - ray.origin).dot(ray.dir) + offset;
            let p = ray.origin + ray.dir * t.max(MIN_RAY_DEPTH_M);
            *o = [p.x as f32, p.y as f32, p.z as f32, 0.0];
        }
    }
}

/// Hypotheses for every variable: `[V * M]` points (x, y, z, 0) in metres.
pub fn generate(scene: &Scene, pfs: &[PersonFrame], cfg: &HypConfig) -> crate::Result<Vec<[f32; 4]>> {
    let mut out = vec![[0.0f32; 4]; pfs.len() * NUM_JOINTS * cfg.m];
    let views = crate::evidence::joint_views(scene, pfs);
    generate_into(scene, &scene.heat_chunk(0, scene.frames)?, pfs, &views.cameras, &predict(scene, pfs, &views), cfg, &mut out);
    Ok(out)
}

/// Hypotheses of `pfs`, all of whose frames lie in the heat-map chunk `heat`, into `out`;
/// `seen` (`evidence::JointViews::cameras`) and `predicted` (`predict`) per variable of `pfs`.
/// A joint that two or more views saw is sampled from those views, one that a single view saw
/// on that view's rays (`RayDraw`), one that none saw from every view of the person; where a
/// joint has a prediction (fewer than two views), the second half of its hypotheses is drawn
/// around it, all of them for a joint no view saw that has a bone to its parent.
pub fn generate_into(scene: &Scene, heat: &HeatMaps, pfs: &[PersonFrame], seen: &[u32], predicted: &[Option<Predicted>], cfg: &HypConfig, out: &mut [[f32; 4]]) {
    let m = cfg.m;
    let per_pf = pfs.par_iter().zip(seen.par_chunks(NUM_JOINTS)).zip(predicted.par_chunks(NUM_JOINTS));
    out.par_chunks_mut(NUM_JOINTS * m).zip(per_pf).for_each(|(chunk, ((pf, seen), predicted))| {
        let draws = PersonFrameDraws::new(scene, heat, pf, cfg);
        for (j, hyps) in chunk.chunks_exact_mut(m).enumerate() {
            // With a prediction, its draws take the second half; all of them for a joint no view
            // saw with a bone to a parent (`around_prediction`).
            let from_views = match predicted[j] {
                Some(p) if seen[j] == 0 && p.bone.is_some() => 0,
                Some(_) => m / 2,
                None => m,
            };
            // The views that saw the joint (`evidence`), as a camera bit mask.
            let single = (seen[j].count_ones() == 1).then(|| pf.views.iter().position(|&(c, _)| seen[j] & (1 << c) != 0)).flatten();
            if let Some(vi) = single {
                draws.along_single_view(j, vi, predicted[j], &mut hyps[..from_views]);
            } else if from_views > 0 {
                draws.from_subsets(j, seen[j], from_views, hyps);
            }
            if let Some(pred) = predicted[j] {
                draws.around_prediction(j, &pred, seen[j], from_views, hyps);
            }
        }
    });
}

/// What every joint's draws of one person-frame share.
struct PersonFrameDraws<'a> {
    scene: &'a Scene,
    heat: &'a HeatMaps,
    pf: &'a PersonFrame,
    cfg: &'a HypConfig,
    /// The frame's index in `heat`, and its absolute number (a key of the randomness).
    hf: usize,
    frame_abs: u64,
    /// The person's region in each of its views.
    regions: Vec<[f32; 4]>,
    /// Where the person is, for the rare sample whose rays are parallel.
    centre: DVec3,
}

impl<'a> PersonFrameDraws<'a> {
    fn new(scene: &'a Scene, heat: &'a HeatMaps, pf: &'a PersonFrame, cfg: &'a HypConfig) -> Self {
        let f = pf.frame;
        let regions: Vec<[f32; 4]> = pf.views.iter().map(|&(c, k)| region(scene, f, c, k, cfg.region_margin)).collect();
        let centre_rays: Vec<Ray> = pf
            .views
            .iter()
            .zip(&regions)
            .map(|(&(c, _), r)| scene.cameras[c].ray(DVec2::new(((r[0] + r[2]) / 2.0) as f64, ((r[1] + r[3]) / 2.0) as f64)))
            .collect();
        let centre = triangulate(&centre_rays).unwrap_or(DVec3::ZERO);
        let hf = f - (heat.first_frame - scene.first_frame);
        PersonFrameDraws { scene, heat, pf, cfg, hf, frame_abs: (scene.first_frame + f) as u64, regions, centre }
    }

    /// A joint one view (view index `vi`) saw: on that view's rays (`RayDraw`).
    fn along_single_view(&self, j: usize, vi: usize, predicted: Option<Predicted>, out: &mut [[f32; 4]]) {
        let ((cam, det), region) = (self.pf.views[vi], self.regions[vi]);
        let (around, reach_m) =
            predicted.map_or((self.centre, SINGLE_VIEW_DEPTH_M), |p| (p.centre, (RAY_REACH_SPREADS * p.spread_m).clamp(MIN_RAY_REACH_M, SINGLE_VIEW_DEPTH_M)));
        let kp = self.scene.detections[cam][self.pf.frame][det].joints[j];
        let along = RayDraw { cam, kp, region, around, reach_m, person: self.pf.person, joint: j, frame_abs: self.frame_abs };
        along.draw(self.scene, self.heat, self.hf, self.cfg.seed, out);
    }

    /// A joint two or more views saw (from those views) or none saw (from every view of the
    /// person): triangulated from the camera subsets of the views ranked by their strongest
    /// cell (`subsets`), the m draws dealt among the subsets; the first `keep` are written (the
    /// rest belong to a prediction's draws, and the subsets' shares stay those of m).
    fn from_subsets(&self, j: usize, seen: u32, keep: usize, out: &mut [[f32; 4]]) {
        let (scene, heat, pf, m) = (self.scene, self.heat, self.pf, self.cfg.m);
        let detected: Vec<bool> = pf.views.iter().map(|&(c, _)| seen & (1 << c) != 0).collect();
        let use_detected = seen.count_ones() >= 2;
        // (view index, pmf or None for "no evidence: sample uniformly in the region")
        let mut ranked: Vec<(usize, Option<RegionPmf>)> = pf
            .views
            .iter()
            .enumerate()
            .filter(|(vi, _)| !use_detected || detected[*vi])
            .map(|(vi, &(c, det))| {
                (vi, RegionPmf::masked(heat.map(self.hf, c, j), heat.layouts[c], self.regions[vi], others_mask(scene, pf.frame, c, det, j, self.regions[vi])))
            })
            .collect();
        ranked.sort_by(|a, b| {
            let pa = a.1.as_ref().map_or(0.0, |p| p.peak);
            let pb = b.1.as_ref().map_or(0.0, |p| p.peak);
            pb.total_cmp(&pa).then(a.0.cmp(&b.0))
        });
        let subs = subsets(ranked.len(), self.cfg.max_pair_cameras);
        let (base, extra) = (m / subs.len(), m % subs.len());
        let mut s_idx = 0usize;
        for (si, sub) in subs.iter().enumerate() {
            let n = base + usize::from(si < extra);
            // Per camera of the subset, the order in which its draws take the CDF's slices.
            let strata: Vec<Vec<usize>> = sub
                .iter()
                .map(|&r| {
                    let cam = pf.views[ranked[r].0].0 as u64;
                    let mut order: Vec<usize> = (0..n.saturating_sub(1)).collect();
                    order.sort_by_key(|&i| rng::hash(self.cfg.seed, &[self.frame_abs, pf.person as u64, j as u64, si as u64, cam, i as u64, 0x5354_5241]));
                    order
                })
                .collect();
            for k in 0..n {
                if s_idx == keep {
                    return;
                }
                let mut point = None;
                for attempt in 0..4u64 {
                    let rays: Vec<Ray> = sub
                        .iter()
                        .zip(&strata)
                        .map(|(&r, order)| {
                            let (vi, pmf) = &ranked[r];
                            let px = self.subset_pixel(j, *vi, pmf.as_ref(), detected[*vi], [s_idx, k, n], order, attempt);
                            scene.cameras[pf.views[*vi].0].ray(DVec2::new(px[0], px[1]))
                        })
                        .collect();
                    point = triangulate(&rays);
                    if point.is_some() {
                        break;
                    }
                }
                let p = point.unwrap_or(self.centre);
                out[s_idx] = [p.x as f32, p.y as f32, p.z as f32, 0.0];
                s_idx += 1;
            }
        }
    }

    /// The pixel of view `vi` for draw k of n of a subset (s_idx: the draw's index among the
    /// joint's), on its `attempt`.
    #[allow(clippy::too_many_arguments)]
    fn subset_pixel(&self, j: usize, vi: usize, pmf: Option<&RegionPmf>, detected: bool, [s_idx, k, n]: [usize; 3], order: &[usize], attempt: u64) -> [f64; 2] {
        let (c, det) = self.pf.views[vi];
        let key = |w: u64| [self.frame_abs, self.pf.person as u64, j as u64, s_idx as u64, attempt, c as u64, w];
        let u = |w: u64| rng::uniform(self.cfg.seed, &key(w));
        let layout: MapLayout = self.heat.layouts[c];
        match pmf {
            // The view's own detection where it holds the joint: the peak its detector gave
            // this person, where the region's strongest cell can be another person's (a
            // bystander behind, an occluder's limb).
            Some(_) if k == 0 && attempt == 0 && detected => {
                let kp = self.scene.detections[c][self.pf.frame][det].joints[j];
                [kp[0] as f64, kp[1] as f64]
            }
            Some(p) if k == 0 && attempt == 0 => p.mode,
            // Stratified: the subset's n - 1 draws from a camera take one slice of its CDF
            // each, the slices dealt to the draws in a random order per camera (a Latin
            // hypercube), so that each camera's draws cover its map evenly and the cameras
            // still pair up at random.
            Some(p) if attempt == 0 => {
                let stratum = order[k - 1] as f64;
                p.sample(layout, (stratum + u(0)) / (n - 1) as f64, u(1), u(2))
            }
            Some(p) => p.sample(layout, u(0), u(1), u(2)),
            None => {
                let g = self.regions[vi];
                [g[0] as f64 + (g[2] - g[0]) as f64 * u(1), g[1] as f64 + (g[3] - g[1]) as f64 * u(2)]
            }
        }
    }

    /// A predicted joint's hypotheses from `first` on: around the prediction (the first at
    /// it), and for a joint no view saw, every other one (or all, around the parent) at the
    /// bone's length from its parent. Such a joint has all its hypotheses here: the views'
    /// maps near it hold other people's peaks or nothing, and the peaks, triangulated alike
    /// frame after frame, made a path the temporal term preferred to any at the bone's length
    /// (Panoptic: a hidden shank at 0.9 m).
    fn around_prediction(&self, j: usize, pred: &Predicted, seen: u32, first: usize, out: &mut [[f32; 4]]) {
        for (k, o) in out.iter_mut().enumerate().skip(first) {
            let g = |axis: u64| {
                if k == first { 0.0 } else { pred.spread_m * rng::normal(self.cfg.seed, &[self.frame_abs, self.pf.person as u64, j as u64, k as u64, axis, 0x5052_4544]) }
            };
            let mut p = pred.centre + DVec3::new(g(0), g(1), g(2));
            if let Some((c, l)) = pred.bone.filter(|_| seen == 0 && (k % 2 == 1 || pred.around_parent)) {
                p = c + (p - c).normalize_or(DVec3::Z) * l;
            }
            *o = [p.x as f32, p.y as f32, p.z as f32, 0.0];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_follow_the_paper_and_stay_bounded() {
        let pairs_of_best_4 = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]].map(|p| p.to_vec());
        assert_eq!(subsets(2, 4), vec![vec![0, 1]]);
        // The paper's three pairs and the triple.
        assert_eq!(subsets(3, 4), vec![vec![0, 1], vec![0, 2], vec![1, 2], vec![0, 1, 2]]);
        // More cameras: the pairs of the best four, and all of them together.
        for n in [4, 5, 16] {
            let mut want = pairs_of_best_4.to_vec();
            want.push((0..n).collect());
            assert_eq!(subsets(n, 4), want, "{n} cameras");
        }
        // A smaller bound on the paired cameras: the pairs of the best two.
        assert_eq!(subsets(5, 2), vec![vec![0, 1], (0..5).collect()]);
    }
}
