//! Which pieces are one person: duplicates (two pieces in one place at the same frames),
//! continuations (a piece that starts where and as another that ended would be by then, with
//! that person's bones) and the chain gap a short piece fits (`fill`).

use super::piece::{BoneLength, Piece};
use crate::poses::PoseFrame;
use crate::model::skeleton::NUM_BONES;
use std::collections::BTreeMap;

/// Two pieces whose torsos are within this on most frames they share are one person (two
/// people's torso centres are further apart than this even when they touch).
pub const DUPLICATE_M: f64 = 0.2;
/// Pieces shorter than this (seconds) are minor: they take no part in continuations, whose
/// chains they could break (a stray frame taking a chain's one next piece), and are put into
/// a gap of a chain afterwards where they fit (`fill`).
pub const MAJOR_S: f64 = 0.5;
/// Where a piece starts may be this far from where the one it continues was heading, plus
/// `WALK_M_S` for each second between them: the error of a torso's position at the very end
/// of a track, where the poses are the worst of it.
pub const REACH_M: f64 = 0.3;
/// How far a person out of sight may have gone, per second.
const WALK_M_S: f64 = 1.5;
/// The end velocities extrapolate a piece at most this long: people stop and turn.
const HORIZON_S: f64 = 0.5;
/// A piece may continue another from a frame this close to its end (seconds): where a window's
/// identities change hands, the last frames of one piece and the first of the next can share
/// frames, one of the two poses poor.
const OVERLAP_S: f64 = 0.2;
/// Beyond this gap (seconds) where a person reappears says little about who it is: a link
/// needs `MIN_SHARED_BONES` bones measured on both pieces (so does one with a piece that is not
/// a person's on most frames).
pub const LONG_GAP_S: f64 = 1.0;
const MIN_SHARED_BONES: usize = 4;
/// Two measurements of one bone differ by more than their standard errors: the pose estimate
/// on one stretch of frames is not that on another (other views, other motion).
const BONE_FLOOR_M: f64 = 0.015;
/// A link's bones agree when the mean over shared bones of (difference / its error)^2 is at
/// most this (3 sigma, root mean square); within it, their sum weighs the link.
const BONE_GATE: f64 = 9.0;
/// What an unlinked end costs, against a link's cost (`continuation`): above any link the
/// gates allow at the default link gap (at most about 75): every link is worth making, and a
/// set of links with one fewer wins only where it costs this much less. Measured on the hour
/// clip: 6 identities, where 25 (a costly link rather left unmade) gave 11.
const LINK_REWARD: f64 = 100.0;

/// The pairs of pieces (indices, lower first) that are duplicates, nearest first: on their
/// shared frames the torso centres are within `DUPLICATE_M` on more than half.
pub fn duplicates(pieces: &[Piece]) -> Vec<(usize, usize)> {
    // Per frame, the pieces there with their centres.
    let mut at: BTreeMap<usize, Vec<(usize, glam::DVec3)>> = BTreeMap::new();
    for (i, p) in pieces.iter().enumerate() {
        for (&f, &c) in p.frames.iter().zip(&p.centres) {
            at.entry(f).or_default().push((i, c));
        }
    }
    // (a, b) -> (shared frames, close frames, sum of distances)
    let mut shared: BTreeMap<(usize, usize), (usize, usize, f64)> = BTreeMap::new();
    for here in at.values() {
        for (x, &(a, ca)) in here.iter().enumerate() {
            for &(b, cb) in &here[x + 1..] {
                let d = (ca - cb).length();
                let s = shared.entry((a.min(b), a.max(b))).or_default();
                s.0 += 1;
                s.1 += (d < DUPLICATE_M) as usize;
                s.2 += d;
            }
        }
    }
    let mut pairs: Vec<(f64, usize, usize)> = shared.into_iter().filter(|(_, s)| 2 * s.1 > s.0).map(|((a, b), s)| (s.2 / s.0 as f64, a, b)).collect();
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    pairs.into_iter().map(|(_, a, b)| (a, b)).collect()
}

/// For each of `partial` (pieces that are not a person's on most frames), the one piece of
/// `people` it duplicates: the joints two or more views saw in both poses within `DUPLICATE_M`
/// of each other (mean) on more than half of its frames, and no other person's piece that near
/// on any of its frames (a mixture of two people's views lies between both). Joints, not torso
/// centres: a person half in view has a centre of the joints seen (`piece::centre`).
pub fn duplicated(poses: &[PoseFrame], people: &[Piece], partial: &[Piece]) -> Vec<Option<usize>> {
    let at: Vec<BTreeMap<usize, usize>> = people.iter().map(|p| p.frames.iter().copied().zip(p.poses.iter().copied()).collect()).collect();
    let near = |a: &PoseFrame, b: &PoseFrame| {
        let seen: Vec<usize> = (0..a.joints.len()).filter(|&j| a.views[j] >= 2 && b.views[j] >= 2).collect();
        let d = |j: usize| (0..3).map(|i| (a.joints[j][i] as f64 - b.joints[j][i] as f64).powi(2)).sum::<f64>().sqrt();
        !seen.is_empty() && seen.iter().map(|&j| d(j)).sum::<f64>() / (seen.len() as f64) < DUPLICATE_M
    };
    partial
        .iter()
        .map(|m| {
            let close = |k: usize| m.frames.iter().zip(&m.poses).filter(|&(f, &i)| at[k].get(f).is_some_and(|&q| near(&poses[i], &poses[q]))).count();
            let close_to: Vec<(usize, usize)> = (0..people.len()).map(|k| (k, close(k))).filter(|&(_, n)| n > 0).collect();
            match close_to[..] {
                [(k, n)] if 2 * n > m.len() => Some(k),
                _ => None,
            }
        })
        .collect()
}

/// (difference / error)^2 of each bone both pieces measured, the worst one left out where
/// `MIN_SHARED_BONES` or more were (one limb the views place badly on one stretch, a knee under
/// a table, says nothing of who it is); and how many were shared.
fn bone_disagreement(a: &[Option<BoneLength>; NUM_BONES], b: &[Option<BoneLength>; NUM_BONES]) -> (Vec<f64>, usize) {
    let mut z2: Vec<f64> = a
        .iter()
        .zip(b)
        .filter_map(|(x, y)| {
            let (x, y) = (x.as_ref()?, y.as_ref()?);
            let err2 = x.error * x.error + y.error * y.error + BONE_FLOOR_M * BONE_FLOOR_M;
            Some((x.length - y.length).powi(2) / err2)
        })
        .collect();
    let shared = z2.len();
    if shared >= MIN_SHARED_BONES {
        z2.sort_by(f64::total_cmp);
        z2.pop();
    }
    (z2, shared)
}

/// The cost of `b` continuing `a` (b starts after a ends, within `max_gap` frames, or on a
/// frame of a's last `OVERLAP_S`), None when it cannot: lower is likelier. Each end
/// extrapolated at its velocity for up to `HORIZON_S` / 2 towards the middle of the gap; the two
/// must meet within the reach, and the bones agree.
pub fn continuation(a: &Piece, b: &Piece, fps: f64, max_gap: usize) -> Option<f64> {
    let gap = b.first() as i64 - a.last() as i64;
    let overlap = (OVERLAP_S * fps).round() as i64;
    if gap > max_gap as i64 || gap < -overlap || b.first() <= a.first() || b.last() <= a.last() {
        return None;
    }
    let dt = gap.max(0) as f64 / fps;
    let half = gap as f64 / fps / 2.0;
    let h = half.clamp(-HORIZON_S / 2.0, HORIZON_S / 2.0);
    let d = ((a.end.pos + a.end.vel * h) - (b.start.pos - b.start.vel * h)).length();
    let reach = REACH_M + WALK_M_S * dt;
    let (z2, shared) = bone_disagreement(&a.bones, &b.bones);
    let bones = z2.iter().sum::<f64>();
    let mean = if z2.is_empty() { 0.0 } else { bones / z2.len() as f64 };
    // Where little says who it is (a long gap, or a piece that is not a person's on most of
    // its frames and may be a mixture), the bones must.
    let needs_bones = dt > LONG_GAP_S || !a.is_a_person() || !b.is_a_person();
    if d >= reach || mean > BONE_GATE || (needs_bones && shared < MIN_SHARED_BONES) {
        return None;
    }
    // Negative log-likelihood: the meeting distance under a normal whose spread grows with
    // the gap (the reach is 3 sigma), each bone under its own normal. The log term makes a short gap
    // likelier than a long one that fits as well: without it a piece would skip the next one
    // and continue one seconds later, whose position says almost nothing.
    let (sigma, sigma0) = (reach / 3.0, REACH_M / 3.0);
    Some(0.5 * (d / sigma).powi(2) + 3.0 * (sigma / sigma0).ln() + 0.5 * bones)
}

/// Links (a, b): b continues a, one to one, the set of least total cost less `LINK_REWARD`
/// per link among every pair `continuation` allows (`matching::min_cost_links`, exact): two
/// people out of sight at once come back in the order that fits both, and a cheap link that
/// would leave two pieces with nothing (A -> C taken from A -> B -> C) is not made.
pub fn continuations(pieces: &[Piece], fps: f64, max_gap: usize) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..pieces.len()).collect();
    order.sort_by_key(|&i| pieces[i].first());
    let mut cost: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    for &a in &order {
        // Only pieces starting after a, near or after its end and within the gap: `order` is
        // by first frame.
        let overlap = (OVERLAP_S * fps).round() as usize;
        let from = order.partition_point(|&i| pieces[i].first() + overlap < pieces[a].last());
        for &b in order[from..].iter().take_while(|&&b| pieces[b].first() <= pieces[a].last() + max_gap) {
            if let Some(c) = continuation(&pieces[a], &pieces[b], fps, max_gap) {
                cost.insert((a, b), c);
            }
        }
    }
    let edges: Vec<(usize, usize, f64)> = cost.iter().map(|(&(a, b), &c)| (a, b, c)).collect();
    super::matching::min_cost_links(pieces.len(), &edges, LINK_REWARD)
}

/// The chain (index into `chains`, each its torso centre by frame) whose gap the short piece
/// `m` fits best: it has no pose on m's frames, and its nearest pose next to m (before or after,
/// within `max_gap` frames) is within reach of m's end there. None when none fits. Only the
/// nearest side is judged: pieces are put in in frame order, so the chain's poses on the far
/// side may be seconds away, across other short pieces not yet in.
pub fn fill(chains: &[BTreeMap<usize, glam::DVec3>], m: &Piece, fps: f64, max_gap: usize) -> Option<usize> {
    let mut best: Option<(f64, usize)> = None;
    for (k, c) in chains.iter().enumerate() {
        if c.range(m.first()..=m.last()).next().is_some() {
            continue;
        }
        let before = c.range(..m.first()).next_back().map(|(&f, &x)| (m.first() - f, (m.centres[0] - x).length()));
        let after = c.range(m.last() + 1..).next().map(|(&f, &x)| (f - m.last(), (x - m.centres[m.len() - 1]).length()));
        let Some((gap, d)) = before.into_iter().chain(after).min_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1))) else { continue };
        let reach = REACH_M + WALK_M_S * gap as f64 / fps;
        if gap > max_gap || d >= reach {
            continue;
        }
        let cost = (d / reach).powi(2);
        if best.is_none_or(|b| cost < b.0) {
            best = Some((cost, k));
        }
    }
    best.map(|b| b.1)
}
