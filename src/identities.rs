//! Who is who over time. Association (paper III.A) starts a new identity whenever a 2D track
//! breaks (a box's IoU with the previous frame's below 0.7, which joints coming and going cause
//! in about one consecutive pair in five), so a long clip would hold thousands of identities
//! for a few people. Two repairs on the 3D poses, both one-to-one and greedy by distance:
//! - `carry`: across temporal windows, on the frames two windows share;
//! - `stitch`: an identity that starts within `max_gap` frames (default `MAX_GAP_FRAMES`,
//!   `--stitch-gap`) of one that ended, and starts within reach of where that one ended
//!   (`REACH_M` plus `SPEED_M_PER_FRAME` per frame between them; where an identity starts and
//!   ends: the median centroid of its first and last `END_FRAMES` frames), continues it.
//!   Identities that overlap in time are never merged. The allowances are per frame, sized for
//!   25 fps; at higher rates they are looser, which only matters when people cross.

use crate::body::NUM_JOINTS;
use crate::poses::PoseFrame;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackConfig {
    /// Frames between the end of one 3D identity and the start of another that continues it
    /// (`stitch`); 0 keeps association's identities as they are.
    pub stitch_gap_frames: usize,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig { stitch_gap_frames: MAX_GAP_FRAMES }
    }
}

pub const MAX_GAP_FRAMES: usize = 12;
pub const REACH_M: f64 = 0.30;
/// 1.25 m/s at 25 fps: walking.
pub const SPEED_M_PER_FRAME: f64 = 0.05;

fn mean_distance(a: &PoseFrame, b: &PoseFrame) -> f64 {
    let d: f64 = (0..NUM_JOINTS).map(|j| (0..3).map(|k| ((a.joints[j][k] - b.joints[j][k]) as f64).powi(2)).sum::<f64>().sqrt()).sum();
    d / NUM_JOINTS as f64
}

/// Global ids for the people of a new window: each takes the id of the previous window's person
/// whose poses on the shared frames are closest (mean joint distance under 0.5 m), one to one;
/// the others get new ids.
pub fn carry(prev: &[PoseFrame], poses: &[PoseFrame], next_id: &mut usize) -> BTreeMap<usize, usize> {
    let mut prev_by: BTreeMap<(usize, usize), &PoseFrame> = BTreeMap::new();
    for p in prev {
        prev_by.insert((p.person, p.frame), p);
    }
    let prev_ids: BTreeSet<usize> = prev.iter().map(|p| p.person).collect();
    let local: BTreeSet<usize> = poses.iter().map(|p| p.person).collect();
    let mut cands = Vec::new();
    for &l in &local {
        for &g in &prev_ids {
            let (mut sum, mut n) = (0.0f64, 0usize);
            for p in poses.iter().filter(|p| p.person == l) {
                if let Some(q) = prev_by.get(&(g, p.frame)) {
                    sum += mean_distance(p, q);
                    n += 1;
                }
            }
            if n > 0 && sum / (n as f64) < 0.5 {
                cands.push((sum / n as f64, l, g));
            }
        }
    }
    cands.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    let mut ids = BTreeMap::new();
    let mut taken = BTreeSet::new();
    for (_, l, g) in cands {
        if !ids.contains_key(&l) && !taken.contains(&g) {
            ids.insert(l, g);
            taken.insert(g);
        }
    }
    for l in local {
        ids.entry(l).or_insert_with(|| {
            *next_id += 1;
            *next_id - 1
        });
    }
    ids
}


/// Frames at each end of an identity whose centroids stand for where it ends and starts: a
/// median over a few frames, because a pose at the very end of a track (people crossing, boxes
/// merging) is often the worst of it.
const END_FRAMES: usize = 5;

fn centroid(p: &PoseFrame) -> [f64; 3] {
    let mut c = [0.0; 3];
    for j in &p.joints {
        for k in 0..3 {
            c[k] += j[k] as f64 / NUM_JOINTS as f64;
        }
    }
    c
}

fn median_point(points: &[[f64; 3]]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let mut v: Vec<f64> = points.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    })
}

/// Joins identities that continue one another (module doc) and renumbers them 0.. in order of
/// first appearance; returns how many there are. `poses` is sorted by (frame, person) after.
pub fn stitch(poses: &mut [PoseFrame], max_gap: usize) -> usize {
    // Per identity, its frames in order with their centroids.
    let mut tracks: BTreeMap<usize, Vec<(usize, [f64; 3])>> = BTreeMap::new();
    for p in poses.iter() {
        tracks.entry(p.person).or_default().push((p.frame, centroid(p)));
    }
    struct Ends {
        first: usize,
        last: usize,
        start: [f64; 3],
        end: [f64; 3],
        k: usize,
    }
    let ends: BTreeMap<usize, Ends> = tracks
        .iter_mut()
        .map(|(&id, t)| {
            t.sort_by_key(|e| e.0);
            let k = t.len().min(END_FRAMES);
            let pts: Vec<[f64; 3]> = t.iter().map(|e| e.1).collect();
            (id, Ends { first: t[0].0, last: t[t.len() - 1].0, start: median_point(&pts[..k]), end: median_point(&pts[pts.len() - k..]), k })
        })
        .collect();
    let mut links = Vec::new();
    for (&a, ea) in &ends {
        for (&b, eb) in &ends {
            if eb.first > ea.last && eb.first - ea.last <= max_gap {
                let d = (0..3).map(|k| (ea.end[k] - eb.start[k]).powi(2)).sum::<f64>().sqrt();
                // The two medians stand about (k - 1) / 2 frames inside their tracks.
                let frames = (eb.first - ea.last) as f64 + (ea.k + eb.k - 2) as f64 / 2.0;
                if d < REACH_M + SPEED_M_PER_FRAME * frames {
                    links.push((d, a, b));
                }
            }
        }
    }
    links.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let (mut next, mut prev): (BTreeMap<usize, usize>, BTreeMap<usize, usize>) = (BTreeMap::new(), BTreeMap::new());
    for (_, a, b) in links {
        if !next.contains_key(&a) && !prev.contains_key(&b) {
            next.insert(a, b);
            prev.insert(b, a);
        }
    }
    // Each chain's head names it; heads numbered by first appearance.
    let head = |mut id: usize| {
        while let Some(&p) = prev.get(&id) {
            id = p;
        }
        id
    };
    let mut heads: Vec<(usize, usize)> = ends.iter().filter(|(id, _)| !prev.contains_key(id)).map(|(&id, e)| (e.first, id)).collect();
    heads.sort();
    let number: BTreeMap<usize, usize> = heads.iter().enumerate().map(|(n, &(_, id))| (id, n)).collect();
    for p in poses.iter_mut() {
        p.person = number[&head(p.person)];
    }
    poses.sort_by_key(|p| (p.frame, p.person));
    number.len()
}
