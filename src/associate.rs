//! Association (paper III.A): 2D people are tracked over time in each camera by bounding-box
//! IoU, and tracks of different cameras are joined into identities by the distance between the
//! closest points of corresponding joint rays. Identity-frames seen by a single camera are dropped.

use crate::model::body::NUM_JOINTS;
use crate::model::camera::{Ray, ray_distance};
use crate::input::scene::Scene;
use glam::DVec2;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AssocConfig {
    /// Minimum bounding-box IoU between consecutive frames to continue a track (paper: 0.7).
    pub iou_min: f32,
    /// Maximum mean closest-point distance between corresponding joint rays, metres, for two
    /// 2D people of one frame to be the same person. The paper's 2 cm assumes near-perfect
    /// detections; a few pixels of noise at 5 m already give 2-3 cm, hence the wider default.
    pub ray_distance_m: f64,
    /// Joints two 2D people must share (both detected) for the ray test.
    pub min_common_joints: usize,
    /// Frames two tracks must match in before they are joined (fewer for shorter tracks).
    pub min_votes: usize,
    /// Joints with a lower detector score are ignored by association.
    pub min_score: f32,
}

impl Default for AssocConfig {
    fn default() -> Self {
        AssocConfig { iou_min: 0.7, ray_distance_m: 0.10, min_common_joints: 4, min_votes: 2, min_score: 0.1 }
    }
}

/// One person at one frame: the frame (relative to the scene's first) and the 2D detection
/// used in each camera that sees them, as (camera, index into `scene.detections[camera][frame]`).
#[derive(Clone, Debug, PartialEq)]
pub struct PersonFrame {
    pub person: usize,
    pub frame: usize,
    pub views: Vec<(usize, usize)>,
}

impl PersonFrame {
    /// The views whose detection of the person holds joint `j` with a score of at least
    /// `min_score`, as (camera, detection).
    pub fn views_with<'a>(&'a self, scene: &'a Scene, j: usize, min_score: f32) -> impl Iterator<Item = (usize, &'a crate::input::scene::Detection2D)> + 'a {
        self.views.iter().map(move |&(c, k)| (c, &scene.detections[c][self.frame][k])).filter(move |(_, d)| d.joints[j][2] >= min_score)
    }
}

pub fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let ix = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let iy = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = ix * iy;
    let area = |r: [f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }
}

/// Associate the scene's 2D people. Returns person-frames sorted by (frame, person); persons
/// are numbered 0.. in order of first appearance.
pub fn associate(scene: &Scene, cfg: &AssocConfig) -> Vec<PersonFrame> {
    let tracks = camera_tracks(scene, cfg);
    let votes = cross_view_votes(scene, cfg, &tracks);
    let mut uf = join_tracks(&tracks, votes, cfg);
    person_frames(&tracks, &mut uf)
}

/// 2D people tracked over time in each camera.
struct Tracks {
    /// `of[c][f][k]`: the track of camera c's detection k at frame f (a global track index).
    of: Vec<Vec<Vec<usize>>>,
    /// Each track's camera and its frames, in order.
    camera: Vec<usize>,
    frames: Vec<Vec<usize>>,
}

/// Phase 1: each camera's detections chained frame to frame by bounding-box IoU, greedily,
/// the largest overlaps first.
fn camera_tracks(scene: &Scene, cfg: &AssocConfig) -> Tracks {
    let mut tracks = Tracks { of: vec![Vec::new(); scene.cameras.len()], camera: Vec::new(), frames: Vec::new() };
    for c in 0..scene.cameras.len() {
        let mut prev: Vec<(Option<[f32; 4]>, usize)> = Vec::new();
        for f in 0..scene.frames {
            let dets = &scene.detections[c][f];
            let boxes: Vec<Option<[f32; 4]>> = dets.iter().map(|d| d.bbox()).collect();
            let mut pairs = Vec::new();
            for (k, b) in boxes.iter().enumerate() {
                for (pk, (pb, _)) in prev.iter().enumerate() {
                    if let (Some(b), Some(pb)) = (b, pb) {
                        let v = iou(*b, *pb);
                        if v >= cfg.iou_min {
                            pairs.push((v, k, pk));
                        }
                    }
                }
            }
            pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
            let mut ids = vec![usize::MAX; dets.len()];
            let mut used = vec![false; prev.len()];
            for (_, k, pk) in pairs {
                if ids[k] == usize::MAX && !used[pk] {
                    ids[k] = prev[pk].1;
                    used[pk] = true;
                }
            }
            for id in ids.iter_mut() {
                if *id == usize::MAX {
                    *id = tracks.camera.len();
                    tracks.camera.push(c);
                    tracks.frames.push(Vec::new());
                }
                tracks.frames[*id].push(f);
            }
            prev = boxes.into_iter().zip(ids.iter().copied()).collect();
            tracks.of[c].push(ids);
        }
    }
    tracks
}

/// Phase 2: in each frame and pair of cameras, 2D people matched one to one by the mean
/// distance of their joints' rays, closest first; each match is a vote for its track pair.
fn cross_view_votes(scene: &Scene, cfg: &AssocConfig, tracks: &Tracks) -> std::collections::BTreeMap<(usize, usize), usize> {
    let n_cam = scene.cameras.len();
    let mut votes: std::collections::BTreeMap<(usize, usize), usize> = Default::default();
    for f in 0..scene.frames {
        let rays: Vec<Vec<[Option<Ray>; NUM_JOINTS]>> = (0..n_cam)
            .map(|c| {
                scene.detections[c][f]
                    .iter()
                    .map(|d| {
                        std::array::from_fn(|j| {
                            let k = d.joints[j];
                            (k[2] >= cfg.min_score).then(|| scene.cameras[c].ray(DVec2::new(k[0] as f64, k[1] as f64)))
                        })
                    })
                    .collect()
            })
            .collect();
        for c1 in 0..n_cam {
            for c2 in c1 + 1..n_cam {
                let mut cands = Vec::new();
                for (k1, r1) in rays[c1].iter().enumerate() {
                    for (k2, r2) in rays[c2].iter().enumerate() {
                        let (mut sum, mut n) = (0.0, 0);
                        for j in 0..NUM_JOINTS {
                            if let (Some(a), Some(b)) = (&r1[j], &r2[j]) {
                                sum += ray_distance(a, b);
                                n += 1;
                            }
                        }
                        if n >= cfg.min_common_joints && sum / (n as f64) < cfg.ray_distance_m {
                            cands.push((sum / n as f64, k1, k2));
                        }
                    }
                }
                cands.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
                let (mut u1, mut u2) = (vec![false; rays[c1].len()], vec![false; rays[c2].len()]);
                for (_, k1, k2) in cands {
                    if !u1[k1] && !u2[k2] {
                        u1[k1] = true;
                        u2[k2] = true;
                        let (t1, t2) = (tracks.of[c1][f][k1], tracks.of[c2][f][k2]);
                        *votes.entry((t1.min(t2), t1.max(t2))).or_default() += 1;
                    }
                }
            }
        }
    }
    votes
}

/// Phase 3: tracks joined, most votes first, never putting two tracks of one camera that
/// overlap in time into one identity.
fn join_tracks(tracks: &Tracks, votes: std::collections::BTreeMap<(usize, usize), usize>, cfg: &AssocConfig) -> UnionFind {
    let n_tracks = tracks.camera.len();
    let mut uf = UnionFind { parent: (0..n_tracks).collect() };
    let mut members: Vec<Vec<usize>> = (0..n_tracks).map(|t| vec![t]).collect();
    let mut edges: Vec<((usize, usize), usize)> = votes.into_iter().collect();
    edges.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let overlaps = |a: &[usize], b: &[usize]| {
        let (mut i, mut j) = (0, 0);
        while i < a.len() && j < b.len() {
            match a[i].cmp(&b[j]) {
                std::cmp::Ordering::Equal => return true,
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
            }
        }
        false
    };
    for ((t1, t2), n) in edges {
        let need = cfg.min_votes.min(tracks.frames[t1].len()).min(tracks.frames[t2].len());
        if n < need {
            continue;
        }
        let (r1, r2) = (uf.find(t1), uf.find(t2));
        if r1 == r2 {
            continue;
        }
        let conflict = members[r1].iter().any(|&a| {
            members[r2].iter().any(|&b| tracks.camera[a] == tracks.camera[b] && overlaps(&tracks.frames[a], &tracks.frames[b]))
        });
        if conflict {
            continue;
        }
        uf.parent[r2] = r1;
        let moved = std::mem::take(&mut members[r2]);
        members[r1].extend(moved);
    }
    uf
}

/// Phase 4: the person-frames of the joined tracks with at least two views, identities
/// numbered by first appearance.
fn person_frames(tracks: &Tracks, uf: &mut UnionFind) -> Vec<PersonFrame> {
    let mut by_root: std::collections::BTreeMap<usize, Vec<(usize, usize, usize)>> = Default::default();
    for (c, per_frame) in tracks.of.iter().enumerate() {
        for (f, ids) in per_frame.iter().enumerate() {
            for (k, &t) in ids.iter().enumerate() {
                by_root.entry(uf.find(t)).or_default().push((f, c, k));
            }
        }
    }
    let mut people: Vec<Vec<(usize, Vec<(usize, usize)>)>> = Vec::new();
    for (_, mut obs) in by_root {
        obs.sort();
        let mut frames_of: Vec<(usize, Vec<(usize, usize)>)> = Vec::new();
        for (f, c, k) in obs {
            match frames_of.last_mut() {
                Some((lf, v)) if *lf == f => v.push((c, k)),
                _ => frames_of.push((f, vec![(c, k)])),
            }
        }
        frames_of.retain(|(_, v)| v.len() >= 2);
        if !frames_of.is_empty() {
            people.push(frames_of);
        }
    }
    people.sort_by(|a, b| (a[0].0, &a[0].1).cmp(&(b[0].0, &b[0].1)));
    let mut out: Vec<PersonFrame> = people
        .into_iter()
        .enumerate()
        .flat_map(|(person, fs)| fs.into_iter().map(move |(frame, views)| PersonFrame { person, frame, views }))
        .collect();
    out.sort_by_key(|pf| (pf.frame, pf.person));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::synth::{SynthConfig, generate};

    #[test]
    fn iou_of_boxes() {
        assert_eq!(iou([0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 2.0, 2.0]), 1.0);
        assert!((iou([0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(iou([0.0, 0.0, 1.0, 1.0], [2.0, 2.0, 3.0, 3.0]), 0.0);
    }

    /// The actor whose projected true joints lie closest to a detection (mean over its joints).
    fn actor_of(scene: &Scene, c: usize, f: usize, k: usize) -> usize {
        let d = &scene.detections[c][f][k];
        let actors = &scene.gt.as_ref().unwrap().frames[f].actors;
        let dist = |a: &crate::input::scene::GtActor| {
            let (mut sum, mut n) = (0.0, 0);
            for j in (0..NUM_JOINTS).filter(|&j| d.joints[j][2] > 0.0) {
                if let Some(q) = scene.cameras[c].project(glam::DVec3::from(a.joints_m[j])) {
                    sum += (q - DVec2::new(d.joints[j][0] as f64, d.joints[j][1] as f64)).length();
                    n += 1;
                }
            }
            if n == 0 { f64::MAX } else { sum / n as f64 }
        };
        actors.iter().min_by(|a, b| dist(a).total_cmp(&dist(b))).unwrap().id
    }

    /// Association may cut an actor's identity in time (the 3D tracking joins such pieces,
    /// `identities/`), but each identity is one actor, no frame has two identities of one actor,
    /// and every actor is found in nearly every frame.
    #[test]
    fn synthetic_identities_are_one_actor_each_and_cover_every_actor() {
        let cfg = SynthConfig { frames: 40, ..Default::default() };
        let scene = generate(&cfg);
        let pfs = associate(&scene, &AssocConfig::default());
        let people = pfs.iter().map(|p| p.person).max().unwrap() + 1;
        let mut actor_of_identity = Vec::new();
        for person in 0..people {
            let mut counts = std::collections::BTreeMap::<usize, usize>::new();
            for pf in pfs.iter().filter(|p| p.person == person) {
                for &(c, k) in &pf.views {
                    *counts.entry(actor_of(&scene, c, pf.frame, k)).or_default() += 1;
                }
            }
            let total: usize = counts.values().sum();
            let (&actor, &n) = counts.iter().max_by_key(|e| *e.1).unwrap();
            assert!(n * 100 >= total * 98, "identity {person}: {n} of {total} views are actor {actor}'s ({counts:?})");
            actor_of_identity.push(actor);
        }
        for f in 0..cfg.frames {
            let mut actors: Vec<usize> = pfs.iter().filter(|p| p.frame == f).map(|p| actor_of_identity[p.person]).collect();
            actors.sort();
            let found = actors.len();
            actors.dedup();
            assert_eq!(actors.len(), found, "frame {f}: two identities of one actor");
        }
        for actor in 0..cfg.people {
            let frames = pfs.iter().filter(|p| actor_of_identity[p.person] == actor).count();
            assert!(frames * 10 >= cfg.frames * 9, "actor {actor} found in {frames} of {} frames", cfg.frames);
        }
        // Each identity-frame uses each camera at most once.
        for pf in &pfs {
            let mut cams: Vec<usize> = pf.views.iter().map(|v| v.0).collect();
            cams.dedup();
            assert_eq!(cams.len(), pf.views.len());
        }
    }
}
