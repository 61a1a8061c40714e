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
    let n_cam = scene.cameras.len();
    let frames = scene.frames;
    // 1. Tracks per camera. track[c][f][k] is a global track index.
    let mut track: Vec<Vec<Vec<usize>>> = vec![Vec::new(); n_cam];
    let mut track_cam: Vec<usize> = Vec::new();
    let mut track_frames: Vec<Vec<usize>> = Vec::new();
    for c in 0..n_cam {
        let mut prev: Vec<(Option<[f32; 4]>, usize)> = Vec::new();
        for f in 0..frames {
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
                    *id = track_cam.len();
                    track_cam.push(c);
                    track_frames.push(Vec::new());
                }
                track_frames[*id].push(f);
            }
            prev = boxes.into_iter().zip(ids.iter().copied()).collect();
            track[c].push(ids);
        }
    }

    // 2. Cross-view matches per frame, voted per track pair.
    let mut votes: std::collections::BTreeMap<(usize, usize), usize> = Default::default();
    for f in 0..frames {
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
                        let (t1, t2) = (track[c1][f][k1], track[c2][f][k2]);
                        *votes.entry((t1.min(t2), t1.max(t2))).or_default() += 1;
                    }
                }
            }
        }
    }

    // 3. Join tracks, strongest evidence first, never putting two tracks of one camera that
    //    overlap in time into one identity.
    let n_tracks = track_cam.len();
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
        let need = cfg.min_votes.min(track_frames[t1].len()).min(track_frames[t2].len());
        if n < need {
            continue;
        }
        let (r1, r2) = (uf.find(t1), uf.find(t2));
        if r1 == r2 {
            continue;
        }
        let conflict = members[r1].iter().any(|&a| {
            members[r2].iter().any(|&b| track_cam[a] == track_cam[b] && overlaps(&track_frames[a], &track_frames[b]))
        });
        if conflict {
            continue;
        }
        uf.parent[r2] = r1;
        let moved = std::mem::take(&mut members[r2]);
        members[r1].extend(moved);
    }

    // 4. Person-frames with at least two views; number identities by first appearance.
    let mut by_root: std::collections::BTreeMap<usize, Vec<(usize, usize, usize)>> = Default::default();
    for c in 0..n_cam {
        for f in 0..frames {
            for (k, &t) in track[c][f].iter().enumerate() {
                let root = uf.find(t);
                by_root.entry(root).or_default().push((f, c, k));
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

    #[test]
    fn synthetic_people_are_found_once_each() {
        let cfg = SynthConfig { frames: 40, ..Default::default() };
        let scene = generate(&cfg);
        let pfs = associate(&scene, &AssocConfig::default());
        let people = pfs.iter().map(|p| p.person).max().unwrap() + 1;
        assert!(people >= cfg.people && people <= cfg.people + 2, "{people} identities for {} people", cfg.people);
        // Nearly every (person, frame) is reconstructible.
        assert!(pfs.len() >= cfg.frames * cfg.people * 9 / 10, "{} person-frames", pfs.len());
        // Each identity-frame uses each camera at most once.
        for pf in &pfs {
            let mut cams: Vec<usize> = pf.views.iter().map(|v| v.0).collect();
            cams.dedup();
            assert_eq!(cams.len(), pf.views.len());
        }
    }
}
