//! Who is who over a whole recording. Association (paper III.A) starts a new identity
//! whenever a 2D track breaks (a box's IoU with the previous frame's below 0.7, which joints
//! coming and going cause in about one consecutive pair in five), people are joined across
//! views by their rays, and each window's identities are carried into the next on the frames
//! the two share (`carry`). What comes out is one person in many pieces, a person seen twice
//! (views split into two groups), and the odd ghost (views of different people joined).
//! `track` makes one identity per person of them, on the 3D poses (docs/DESIGN.md has the
//! figures):
//!
//! 0. an identity is split where its torso jumps further than a person moves (`split_at_jumps`);
//! 1. a piece most of whose frames are not a person's (`piece::looks_like_a_person`: a person
//!    half in view, or views of two people joined) is merged only into the one person whose
//!    duplicate it is (`link::duplicated`) and continues someone only where its bones say so;
//! 2. duplicates: two pieces in one place on most frames they share (`link::DUPLICATE_M`) are
//!    one person, each frame keeping the pose more cameras saw;
//! 3. continuations among pieces of `link::MAJOR_S` or more: a piece that starts where another
//!    one, ended, was heading, with the same bones, continues it (`link::continuation`, a
//!    negative log-likelihood; the set of links of least total cost, `matching`), gaps up to
//!    `link::LONG_GAP_S` first, then up to `link_gap_s`;
//! 4. the pieces still shorter than an identity go into a chain's gap where they fit
//!    (`link::fill`), those of a person half in view too (legs first, walking in);
//! 5. an identity not a person's on most frames, or shorter than `min_duration_s` (or half the
//!    clip), is a ghost.
//!
//! Ghosts are left out of the output and counted (`Tracked::ghosts`); `keep_ghosts` keeps
//! them, numbered after the people. Deterministic: every choice is ordered by cost, then index.

mod link;
mod matching;
mod piece;

use crate::model::body::NUM_JOINTS;
pub use crate::poses::{Ghost, GhostReason, Tracked};
use crate::poses::PoseFrame;
use piece::Piece;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackConfig {
    /// Longest time (seconds) between the end of one piece and the start of another that
    /// continues it; 0 joins none (duplicates are still merged).
    pub link_gap_s: f32,
    /// An identity with fewer frames than this many seconds' worth (or half the clip, if
    /// shorter) is a ghost.
    pub min_duration_s: f32,
    /// Keep the ghosts in the output (numbered after the people) instead of leaving them out.
    pub keep_ghosts: bool,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig { link_gap_s: DEFAULT_LINK_GAP_S, min_duration_s: DEFAULT_MIN_DURATION_S, keep_ghosts: false }
    }
}

pub const DEFAULT_LINK_GAP_S: f32 = 10.0;
pub const DEFAULT_MIN_DURATION_S: f32 = 1.0;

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



struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] != x {
            self.0[x] = self.0[self.0[x]];
            x = self.0[x];
        }
        x
    }
}

/// Evidence of a pose, for choosing between duplicates: the cameras that saw its joints, then
/// its confidence.
fn evidence(p: &PoseFrame) -> (u32, f32) {
    (p.views.iter().map(|&v| v as u32).sum(), p.joints.iter().map(|j| j[3]).sum())
}

/// Adds `idx` to one identity's pose per frame (`frames`), keeping at each frame the pose with
/// the most evidence; returns how many poses were left out.
fn keep_best(poses: &[PoseFrame], frames: &mut BTreeMap<usize, usize>, idx: &[usize]) -> usize {
    let mut left_out = 0;
    for &i in idx {
        match frames.get(&poses[i].frame) {
            Some(&j) => {
                left_out += 1;
                if evidence(&poses[i]).partial_cmp(&evidence(&poses[j])) == Some(std::cmp::Ordering::Greater) {
                    frames.insert(poses[i].frame, i);
                }
            }
            None => {
                frames.insert(poses[i].frame, i);
            }
        }
    }
    left_out
}

/// The pieces that `links` (a, b: b continues a) chain together, one piece per chain; a
/// continuation may share a few frames with the piece before it (`keep_best`).
fn join(poses: &[PoseFrame], pieces: &[Piece], links: &[(usize, usize)], fps: f64, duplicate_poses: &mut usize) -> Vec<Piece> {
    let next: BTreeMap<usize, usize> = links.iter().copied().collect();
    let has_prev: BTreeSet<usize> = links.iter().map(|l| l.1).collect();
    let mut out = Vec::new();
    for head in (0..pieces.len()).filter(|k| !has_prev.contains(k)) {
        let mut frames = BTreeMap::new();
        let mut k = Some(head);
        while let Some(p) = k {
            *duplicate_poses += keep_best(poses, &mut frames, &pieces[p].poses);
            k = next.get(&p).copied();
        }
        out.push(Piece::new(poses, frames.into_values().collect(), fps));
    }
    out
}

/// One identity's poses (`idx`) split where its torso moves further from one of its frames to
/// the next than a person can (`link::REACH_M` plus `piece::MAX_SPEED_M_S` for the time
/// between): the association has put two people in one identity there, and the halves are
/// tracked apart.
fn split_at_jumps(poses: &[PoseFrame], mut idx: Vec<usize>, fps: f64) -> Vec<Vec<usize>> {
    idx.sort_by_key(|&i| poses[i].frame);
    let mut out = vec![Vec::new()];
    for (k, &i) in idx.iter().enumerate() {
        if k > 0 {
            let j = idx[k - 1];
            let dt = (poses[i].frame - poses[j].frame) as f64 / fps;
            if (piece::centre(&poses[i]) - piece::centre(&poses[j])).length() > link::REACH_M + piece::MAX_SPEED_M_S * dt {
                out.push(Vec::new());
            }
        }
        out.last_mut().unwrap().push(i);
    }
    out
}

/// One identity per person (module doc): `poses` relabelled, people 0.. by first appearance
/// (then the kept ghosts), sorted by (frame, person). `clip_frames` is the clip's length.
pub fn track(poses: Vec<PoseFrame>, fps: f32, clip_frames: usize, cfg: &TrackConfig) -> (Vec<PoseFrame>, Tracked) {
    let fps = fps as f64;
    let mut by_id: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, p) in poses.iter().enumerate() {
        by_id.entry(p.person).or_default().push(i);
    }
    // Pieces that are not a person's on most frames take no part in merging duplicates (a
    // mixture of two people's views is near both) but may be the duplicate of one person, or
    // continue one, position and bones fitting.
    let (mut pieces, mut odd) = (Vec::new(), Vec::new());
    for idx in by_id.into_values().flat_map(|idx| split_at_jumps(&poses, idx, fps)) {
        let piece = Piece::new(&poses, idx, fps);
        if piece.is_a_person() { pieces.push(piece) } else { odd.push(piece) }
    }
    let mut duplicate_poses = 0;
    let mut pieces = merge_duplicates(&poses, pieces, fps, &mut duplicate_poses);
    let mut odd = absorb_duplicated(&poses, &mut pieces, odd, fps, &mut duplicate_poses);
    pieces.append(&mut odd);

    // Continuations among the major pieces, short gaps first, so that a person back after
    // seconds is one piece with bones measured over all of it, not many short ones, when the
    // long gaps are decided; then the minor pieces into the gaps they fit.
    let max_gap = (cfg.link_gap_s as f64 * fps).round() as usize;
    let short_gap = max_gap.min((link::LONG_GAP_S * fps).round() as usize);
    let min_frames = ((cfg.min_duration_s as f64 * fps).round() as usize).min(clip_frames / 2).max(1);
    let major = ((link::MAJOR_S * fps).round() as usize).clamp(2, min_frames.max(2));
    let (mut pieces, minor): (Vec<Piece>, Vec<Piece>) = pieces.into_iter().partition(|p| p.len() >= major);
    for gap in [short_gap, max_gap] {
        if gap == 0 {
            continue;
        }
        pieces = join(&poses, &pieces, &link::continuations(&pieces, fps, gap), fps, &mut duplicate_poses);
    }
    // Pieces still shorter than an identity may go into a gap of a long one.
    let (long, short): (Vec<Piece>, Vec<Piece>) = pieces.into_iter().partition(|p| p.len() >= min_frames);
    let gaps = Gaps { fps, max_gap, short_gap };
    let pieces = gaps.fill(&poses, long, short.into_iter().chain(minor).collect(), &mut duplicate_poses);
    let (mut people, mut ghosts) = (Vec::new(), Vec::new());
    for piece in pieces {
        if !piece.is_a_person() {
            ghosts.push((piece.poses, GhostReason::NotAPerson));
        } else if piece.len() < min_frames {
            ghosts.push((piece.poses, GhostReason::TooShort));
        } else {
            people.push(piece.poses);
        }
    }
    let people_count = people.len();
    let (out, ghosts) = number(poses, people, ghosts, cfg.keep_ghosts);
    (out, Tracked { people: people_count, ghosts, duplicate_poses })
}

/// Duplicates: one piece per group of pieces that are one person, each frame's pose the
/// best-seen of the group's (`keep_best`, its poses counted in `duplicate_poses`).
fn merge_duplicates(poses: &[PoseFrame], pieces: Vec<Piece>, fps: f64, duplicate_poses: &mut usize) -> Vec<Piece> {
    let mut uf = UnionFind((0..pieces.len()).collect());
    for (a, b) in link::duplicates(&pieces) {
        let (ra, rb) = (uf.find(a), uf.find(b));
        if ra != rb {
            uf.0[ra.max(rb)] = ra.min(rb);
        }
    }
    let mut groups: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
    for (k, piece) in pieces.iter().enumerate() {
        let frames = groups.entry(uf.find(k)).or_default();
        *duplicate_poses += keep_best(poses, frames, &piece.poses);
    }
    groups.into_values().map(|f| Piece::new(poses, f.into_values().collect(), fps)).collect()
}

/// The pieces of `partial` that duplicate one of `people` (`link::duplicated`: a person seen
/// twice, once by a few views) put into it, each frame keeping the better-seen pose; returns
/// the others.
fn absorb_duplicated(poses: &[PoseFrame], people: &mut [Piece], partial: Vec<Piece>, fps: f64, duplicate_poses: &mut usize) -> Vec<Piece> {
    let into = link::duplicated(poses, people, &partial);
    let mut rest = Vec::new();
    let mut extra: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (m, k) in partial.into_iter().zip(into) {
        match k {
            Some(k) => extra.entry(k).or_default().extend(m.poses),
            None => rest.push(m),
        }
    }
    for (k, idx) in extra {
        people[k] = with_poses(poses, &people[k], &idx, fps, duplicate_poses);
    }
    rest
}

/// `piece` with the poses `extra` put in, each frame keeping the better-seen pose (`keep_best`,
/// the others counted in `duplicate_poses`).
fn with_poses(poses: &[PoseFrame], piece: &Piece, extra: &[usize], fps: f64, duplicate_poses: &mut usize) -> Piece {
    let mut frames = BTreeMap::new();
    *duplicate_poses += keep_best(poses, &mut frames, &piece.poses) + keep_best(poses, &mut frames, extra);
    Piece::new(poses, frames.into_values().collect(), fps)
}

/// The gaps of the long pieces, and how far a short piece may lie from them (frames).
struct Gaps {
    fps: f64,
    max_gap: usize,
    short_gap: usize,
}

impl Gaps {
    /// The long pieces with the short ones that fit their gaps put in (`link::fill`), then the
    /// short ones left.
    fn fill(&self, poses: &[PoseFrame], mut long: Vec<Piece>, mut rest: Vec<Piece>, duplicate_poses: &mut usize) -> Vec<Piece> {
        let mut centres: Vec<BTreeMap<usize, glam::DVec3>> = long.iter().map(|p| p.frames.iter().copied().zip(p.centres.iter().copied()).collect()).collect();
        let mut into: Vec<Vec<usize>> = vec![Vec::new(); long.len()];
        rest.sort_by_key(|p| (p.first(), p.last()));
        // In frame order, and again while any went in: a piece before a chain's start is judged
        // against the chain's first pose, which the short pieces between may still have to bring
        // closer.
        loop {
            let mut left = Vec::new();
            let before = rest.len();
            for m in rest {
                match (self.max_gap > 0).then(|| link::fill(&centres, &m, self.fps, self.short_gap)).flatten() {
                    Some(k) => {
                        centres[k].extend(m.frames.iter().copied().zip(m.centres.iter().copied()));
                        into[k].extend(m.poses);
                    }
                    None => left.push(m),
                }
            }
            rest = left;
            if rest.len() == before {
                break;
            }
        }
        for (k, extra) in into.into_iter().enumerate().filter(|(_, e)| !e.is_empty()) {
            long[k] = with_poses(poses, &long[k], &extra, self.fps, duplicate_poses);
        }
        long.append(&mut rest);
        long
    }
}

/// The poses of `people` numbered 0.. by first frame, then the ghosts by first frame (their
/// poses kept only with `keep_ghosts`), sorted by (frame, person); and the ghosts' report.
fn number(poses: Vec<PoseFrame>, mut people: Vec<Vec<usize>>, mut ghosts: Vec<(Vec<usize>, GhostReason)>, keep_ghosts: bool) -> (Vec<PoseFrame>, Vec<Ghost>) {
    let first = |idx: &Vec<usize>| idx.iter().map(|&i| (poses[i].frame, poses[i].person)).min().unwrap();
    people.sort_by_key(first);
    ghosts.sort_by_key(|g| first(&g.0));
    let mut id_of: Vec<Option<usize>> = vec![None; poses.len()];
    for (id, idx) in people.iter().enumerate() {
        for &i in idx {
            id_of[i] = Some(id);
        }
    }
    let mut report = Vec::new();
    for (k, (idx, reason)) in ghosts.iter().enumerate() {
        let id = keep_ghosts.then_some(people.len() + k);
        for &i in idx {
            id_of[i] = id;
        }
        let frames: BTreeSet<usize> = idx.iter().map(|&i| poses[i].frame).collect();
        report.push(Ghost { id, first_frame: *frames.first().unwrap(), last_frame: *frames.last().unwrap(), frames: frames.len(), reason: *reason });
    }
    let mut out: Vec<PoseFrame> = Vec::with_capacity(poses.len());
    for (mut p, id) in poses.into_iter().zip(id_of) {
        if let Some(person) = id {
            p.person = person;
            out.push(p);
        }
    }
    out.sort_by_key(|p| (p.frame, p.person));
    (out, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::synth::{SynthConfig, generate};

    /// The ground truth of a synthetic clip as poses (every joint seen by `views` cameras), one
    /// identity per actor.
    fn truth(frames: usize, people: usize) -> Vec<PoseFrame> {
        let scene = generate(&SynthConfig { people, frames, cameras: 2, ..Default::default() });
        let mut out = Vec::new();
        for f in &scene.gt.unwrap().frames {
            for a in &f.actors {
                let joints = a.joints_m.map(|p| [p[0] as f32, p[1] as f32, p[2] as f32, 0.9]);
                out.push(PoseFrame { person: a.id, frame: f.frame, joints, views: [3; NUM_JOINTS] });
            }
        }
        out
    }

    fn relabel(poses: &mut [PoseFrame], person: usize, frames: std::ops::Range<usize>, to: usize) {
        for p in poses.iter_mut().filter(|p| p.person == person && frames.contains(&p.frame)) {
            p.person = to;
        }
    }

    #[test]
    fn pieces_are_joined_duplicates_merged_and_ghosts_counted() {
        let mut poses = truth(200, 2);
        // Person 0 in three pieces, the last after a 1 s gap; person 1 in two.
        relabel(&mut poses, 0, 60..120, 10);
        relabel(&mut poses, 0, 120..200, 11);
        poses.retain(|p| !(p.person == 11 && p.frame < 145));
        relabel(&mut poses, 1, 90..200, 12);
        // A duplicate of person 1 on frames 20-60, seen by fewer cameras, 5 cm off.
        let dup: Vec<PoseFrame> = poses.iter().filter(|p| p.person == 1 && (20..60).contains(&p.frame)).map(|p| {
            let mut q = p.clone();
            q.person = 13;
            q.views = [2; NUM_JOINTS];
            q.joints.iter_mut().for_each(|j| j[0] += 0.05);
            q
        }).collect();
        poses.extend(dup);
        // A short piece far from both (too short), and a mixture with a 1.2 m forearm.
        for f in 100..110 {
            let mut q = poses.iter().find(|p| p.frame == f && p.person == 10).cloned().unwrap();
            q.person = 14;
            q.joints.iter_mut().for_each(|j| j[1] += 4.0);
            poses.push(q.clone());
            q.person = 15;
            q.joints.iter_mut().for_each(|j| j[1] += 4.0);
            q.joints[crate::model::body::R_WRIST][2] += 1.2;
            poses.push(q);
        }
        let n = poses.len();
        let (out, t) = track(poses.clone(), 25.0, 200, &TrackConfig::default());
        assert_eq!(t.people, 2);
        assert_eq!(t.duplicate_poses, 40);
        let reasons: Vec<GhostReason> = t.ghosts.iter().map(|g| g.reason).collect();
        assert_eq!(reasons, vec![GhostReason::TooShort, GhostReason::NotAPerson]);
        assert_eq!(out.len(), n - 40 - 20);
        // Each person's poses under one id, the better-seen of each duplicate kept.
        for p in &out {
            assert!(p.views[0] == 3);
        }
        let ids = |id: usize| out.iter().filter(|p| p.person == id).count();
        assert_eq!((ids(0), ids(1)), (200 - 25, 200));

        // Kept, the ghosts are numbered after the people, by first frame.
        let keep = TrackConfig { keep_ghosts: true, ..Default::default() };
        let (out, t) = track(poses, 25.0, 200, &keep);
        assert_eq!(t.ghosts.iter().map(|g| g.id).collect::<Vec<_>>(), vec![Some(2), Some(3)]);
        assert_eq!(out.len(), n - 40);
    }

    /// A person half in view (legs only, the upper body where the priors put it, 0.6 m off):
    /// walking in before their identity starts, they are its first frames; seen twice, once
    /// that way, the better-seen pose stays. Neither is a ghost.
    #[test]
    fn a_person_half_in_view_joins_their_identity() {
        use crate::model::body::{L_ANKLE, L_HIP, R_ANKLE, R_HIP};
        let legs = [R_ANKLE, crate::model::body::R_KNEE, R_HIP, L_HIP, crate::model::body::L_KNEE, L_ANKLE];
        let half = |p: &PoseFrame, person: usize| {
            let mut q = p.clone();
            q.person = person;
            q.views = std::array::from_fn(|j| if legs.contains(&j) { 2 } else { 0 });
            for (_, x) in q.joints.iter_mut().enumerate().filter(|(j, _)| !legs.contains(j)) {
                x[1] -= 0.6;
            }
            q
        };
        let mut poses = truth(200, 2);
        for p in poses.iter_mut().filter(|p| p.person == 0 && p.frame < 8) {
            *p = half(p, 20);
        }
        let doubled: Vec<PoseFrame> = poses.iter().filter(|p| p.person == 1 && (50..56).contains(&p.frame)).map(|p| half(p, 21)).collect();
        poses.extend(doubled);
        assert!(poses.iter().filter(|p| p.person >= 20).all(|p| !piece::looks_like_a_person(p)));
        let (out, t) = track(poses, 25.0, 200, &TrackConfig::default());
        assert_eq!((t.people, t.ghosts.len(), t.duplicate_poses), (2, 0, 6), "{:?}", t.ghosts);
        let ids = |id: usize| out.iter().filter(|p| p.person == id).count();
        assert_eq!((ids(0), ids(1)), (200, 200));
        assert!(out.iter().filter(|p| (50..56).contains(&p.frame) && p.person == 1).all(|p| p.views[0] == 3));
    }

    #[test]
    fn someone_else_after_a_long_gap_is_a_new_identity() {
        // Person 0 until frame 100; from frame 150 on, at the place person 0 left, someone a
        // fifth smaller (person 0 scaled about the right hip): position allows the link, the
        // bones do not. (Statures 5% apart pass the gate: same-person pieces of real
        // recordings disagree by up to 2.2 mean z^2; the cost then decides among candidates.)
        let poses = truth(100, 1);
        let mut later: Vec<PoseFrame> = truth(250, 1).into_iter().filter(|p| p.frame >= 150).collect();
        let anchor = poses.last().unwrap().joints[crate::model::body::R_HIP];
        for p in &mut later {
            p.person = 1;
            let base = p.joints[crate::model::body::R_HIP];
            for j in p.joints.iter_mut() {
                for k in 0..3 {
                    j[k] = anchor[k] + (j[k] - base[k]) * 0.8;
                }
            }
        }
        let same: Vec<PoseFrame> = later.iter().map(|p| {
            let mut q = p.clone();
            let base = q.joints[crate::model::body::R_HIP];
            for j in q.joints.iter_mut() {
                for k in 0..3 {
                    j[k] = base[k] + (j[k] - base[k]) / 0.8;
                }
            }
            q
        }).collect();
        let joined = |later: &[PoseFrame]| track(poses.iter().chain(later).cloned().collect(), 25.0, 250, &TrackConfig::default()).1.people;
        assert_eq!(joined(&later), 2);
        assert_eq!(joined(&same), 1);
    }
}
