//! Who is who, against ground truth: in each frame the estimated people are matched one to one
//! to the ground-truth actors, nearest first, where their mean joint distance is under
//! `MATCH_M`; then, per actor, how many identities it was given, how often the identity
//! matched to it changed (switches), and in how many unbroken stretches (fragments); and the
//! person-frames that match no actor (ghost frames), whose identities are ghost identities when
//! most of their frames are.

use crate::model::body::NUM_JOINTS;
use crate::poses::PoseFrame;
use crate::input::scene::GroundTruth;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// A pose is an actor's when its mean joint distance to the actor is under this: a third of a
/// stride; a poorly reconstructed pose is off by about half of it.
pub const MATCH_M: f64 = 0.3;

#[derive(Clone, Debug, Default, Serialize)]
pub struct ActorIdentity {
    pub id: usize,
    pub frames: usize,
    /// Frames in which a pose matched the actor.
    pub matched_frames: usize,
    /// The estimated identities matched to it, with their frame counts (most first).
    pub identities: Vec<(usize, usize)>,
    /// Times the identity matched to the actor differs from the one matched at its previous
    /// matched frame.
    pub switches: usize,
    /// The frames at which they happened.
    pub switch_frames: Vec<usize>,
    /// Unbroken stretches of the actor's frames matched to one identity (1 when tracked
    /// perfectly; a frame with no match or a switch starts a new one).
    pub fragments: usize,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct IdentityEvaluation {
    pub actors: Vec<ActorIdentity>,
    /// Estimated identities with a pose on the scored frames.
    pub identities: usize,
    /// Person-frames on the scored frames that match no actor.
    pub ghost_frames: usize,
    /// Identities most of whose person-frames on the scored frames match no actor.
    pub ghost_identities: Vec<usize>,
    pub switches: usize,
}

fn mean_distance(p: &PoseFrame, g: &[[f64; 3]; NUM_JOINTS]) -> f64 {
    let d: f64 = (0..NUM_JOINTS).map(|j| (0..3).map(|k| (p.joints[j][k] as f64 - g[j][k]).powi(2)).sum::<f64>().sqrt()).sum();
    d / NUM_JOINTS as f64
}

/// Identity measures of `poses` against `gt` on the frames `frames` selects (all when `None`),
/// over every ground-truth actor (an actor without ground truth in a frame cannot be matched
/// there, so its poses count as ghost frames).
pub fn evaluate(gt: &GroundTruth, poses: &[PoseFrame], frames: Option<(usize, usize)>) -> IdentityEvaluation {
    let mut by_frame: BTreeMap<usize, Vec<&PoseFrame>> = BTreeMap::new();
    for p in poses {
        by_frame.entry(p.frame).or_default().push(p);
    }
    // Per actor, its frames in order with the identity matched (None: no match).
    let mut tracks: BTreeMap<usize, Vec<(usize, Option<usize>)>> = BTreeMap::new();
    // Per identity: (person-frames on scored frames, of which matched).
    let mut seen: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    let mut ghost_frames = 0;
    for gf in gt.frames.iter().filter(|f| frames.is_none_or(|(a, b)| f.frame >= a && f.frame <= b)) {
        let here = by_frame.get(&gf.frame).map_or(&[][..], |v| v.as_slice());
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ai, a) in gf.actors.iter().enumerate() {
            for (pi, p) in here.iter().enumerate() {
                let d = mean_distance(p, &a.joints_m);
                if d < MATCH_M {
                    pairs.push((d, ai, pi));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
        let (mut actor_of, mut pose_of) = (vec![None; gf.actors.len()], vec![false; here.len()]);
        for (_, ai, pi) in pairs {
            if actor_of[ai].is_none() && !pose_of[pi] {
                actor_of[ai] = Some(here[pi].person);
                pose_of[pi] = true;
            }
        }
        for (a, m) in gf.actors.iter().zip(&actor_of) {
            tracks.entry(a.id).or_default().push((gf.frame, *m));
        }
        for (p, &matched) in here.iter().zip(&pose_of) {
            let s = seen.entry(p.person).or_default();
            s.0 += 1;
            if matched {
                s.1 += 1;
            } else {
                ghost_frames += 1;
            }
        }
    }
    let actors: Vec<ActorIdentity> = tracks
        .into_iter()
        .map(|(id, track)| {
            let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
            let (mut switch_frames, mut fragments, mut last, mut prev) = (Vec::new(), 0, None, None);
            for &(frame, m) in &track {
                if let Some(person) = m {
                    *counts.entry(person).or_default() += 1;
                    if last.is_some_and(|l| l != person) {
                        switch_frames.push(frame);
                    }
                    if prev != Some(Some(person)) {
                        fragments += 1;
                    }
                    last = Some(person);
                }
                prev = Some(m);
            }
            let mut identities: Vec<(usize, usize)> = counts.into_iter().collect();
            identities.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let matched_frames = track.iter().filter(|t| t.1.is_some()).count();
            ActorIdentity { id, frames: track.len(), matched_frames, identities, switches: switch_frames.len(), switch_frames, fragments }
        })
        .collect();
    let ghost_identities = seen.iter().filter(|(_, s)| 2 * s.1 < s.0).map(|(&id, _)| id).collect();
    let identities = seen.keys().collect::<BTreeSet<_>>().len();
    IdentityEvaluation { switches: actors.iter().map(|a| a.switches).sum(), actors, identities, ghost_frames, ghost_identities }
}

/// Switch frames the text lines show per actor (all are in the JSON).
const SHOWN_SWITCHES: usize = 8;

/// One line per actor and one for the rest, for the text summaries.
pub fn lines(e: &IdentityEvaluation) -> Vec<String> {
    let mut out: Vec<String> = e
        .actors
        .iter()
        .map(|a| {
            let ids: Vec<String> = a.identities.iter().map(|(id, n)| format!("{id} ({n})")).collect();
            let ids = if ids.is_empty() { "none".to_string() } else { ids.join(", ") };
            let at: Vec<String> = a.switch_frames.iter().take(SHOWN_SWITCHES).map(|f| f.to_string()).collect();
            let more = if a.switches > SHOWN_SWITCHES { ", ..." } else { "" };
            let at = if at.is_empty() { String::new() } else { format!(" (at {}{more})", at.join(", ")) };
            format!(
                "Actor{:<3} identities {} ({} of {} frames matched)   switches {}{at}   fragments {}",
                a.id + 1,
                ids,
                a.matched_frames,
                a.frames,
                a.switches,
                a.fragments
            )
        })
        .collect();
    let ghosts: Vec<String> = e.ghost_identities.iter().map(|g| g.to_string()).collect();
    out.push(format!(
        "{} identities on these frames; ghost frames (matching no actor) {}; ghost identities {}",
        e.identities,
        e.ghost_frames,
        if ghosts.is_empty() { "none".to_string() } else { format!("{} (id{} {})", ghosts.len(), if ghosts.len() == 1 { "" } else { "s" }, ghosts.join(", ")) }
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::scene::{GtActor, GtFrame};

    fn at(x: f64) -> [[f64; 3]; NUM_JOINTS] {
        std::array::from_fn(|j| [x, 0.0, 0.1 * j as f64])
    }

    fn pose(person: usize, frame: usize, x: f64) -> PoseFrame {
        PoseFrame { person, frame, joints: at(x).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32, 1.0]), views: [2; NUM_JOINTS] }
    }

    #[test]
    fn switches_fragments_and_ghosts_are_counted() {
        // Actors at x = 0 and x = 2 over 6 frames.
        let gt = GroundTruth { frames: (0..6).map(|f| GtFrame { frame: f, actors: vec![GtActor { id: 0, joints_m: at(0.0) }, GtActor { id: 1, joints_m: at(2.0) }] }).collect() };
        let mut poses = Vec::new();
        for f in 0..6 {
            // Actor 0: identity 5, missed at frame 2, identity 6 from frame 4 (one switch,
            // three fragments). Actor 1: identity 7 throughout, 0.1 m off.
            match f {
                2 => {}
                4 | 5 => poses.push(pose(6, f, 0.05)),
                _ => poses.push(pose(5, f, 0.0)),
            }
            poses.push(pose(7, f, 2.1));
        }
        // A ghost 1 m from either actor on frames 0-2, and a pose near actor 1 that loses to 7.
        for f in 0..3 {
            poses.push(pose(9, f, 1.0));
        }
        poses.push(pose(8, 3, 2.2));
        let e = evaluate(&gt, &poses, None);
        let a0 = &e.actors[0];
        assert_eq!((a0.frames, a0.matched_frames, a0.switches, a0.fragments), (6, 5, 1, 3));
        assert_eq!(a0.identities, vec![(5, 3), (6, 2)]);
        let a1 = &e.actors[1];
        assert_eq!((a1.matched_frames, a1.switches, a1.fragments, a1.identities.len()), (6, 0, 1, 1));
        assert_eq!((e.identities, e.ghost_frames, e.switches), (5, 4, 1));
        assert_eq!(e.ghost_identities, vec![8, 9]);
        // Scored on frames 4-5 only: no switch left, no ghost.
        let late = evaluate(&gt, &poses, Some((4, 5)));
        assert_eq!((late.switches, late.ghost_frames, late.actors[0].fragments), (0, 0, 1));
    }
}
