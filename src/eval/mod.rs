//! Evaluation: PCP (strict and mean-endpoint, alpha = 0.5) per actor and per limb group, and
//! MPJPE, against ground truth. Each ground-truth actor is matched, in each frame, to the
//! estimated person with the smallest MPJPE; an actor with no estimate scores 0 on every part.
//! Who is who is scored apart (`identity`).

pub mod identity;
pub mod motion;
pub mod plot;

use crate::model::body::{Endpoint, NUM_JOINTS, PCP_PARTS};
use crate::poses::PoseFrame;
use crate::input::scene::GroundTruth;
use glam::DVec3;
use serde::Serialize;
use std::collections::BTreeMap;

const ALPHA: f64 = 0.5;

/// Percent correct per group (Table I order) and over all parts.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PartScores {
    pub head: f64,
    pub torso: f64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub thigh: f64,
    pub shin: f64,
    pub all: f64,
}

impl PartScores {
    pub fn groups(&self) -> [f64; 6] {
        [self.head, self.torso, self.upper_arm, self.forearm, self.thigh, self.shin]
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct ActorScore {
    pub id: usize,
    pub frames: usize,
    /// Frames in which no estimated person was there to match.
    pub missed_frames: usize,
    pub strict: PartScores,
    pub mean_endpoint: PartScores,
    pub mpjpe_m: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    pub actors: Vec<ActorScore>,
    /// Unweighted mean over actors of the "all parts" score.
    pub strict_average: f64,
    pub mean_endpoint_average: f64,
    /// Mean over actors weighted by their number of frames (the paper's Table I "Average").
    pub strict_weighted: f64,
    pub mean_endpoint_weighted: f64,
    /// Mean per-joint position error over all matched actor-frames, metres.
    pub mpjpe_m: f64,
    pub frames: usize,
}

/// Estimated poses by frame, as f64 points.
fn poses_by_frame(poses: &[PoseFrame]) -> BTreeMap<usize, Vec<[DVec3; NUM_JOINTS]>> {
    let mut by_frame: BTreeMap<usize, Vec<[DVec3; NUM_JOINTS]>> = BTreeMap::new();
    for p in poses {
        by_frame.entry(p.frame).or_default().push(p.joints.map(|j| DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)));
    }
    by_frame
}

/// The candidate with the smallest MPJPE to `g`, with that MPJPE (first of equals).
fn nearest<'a>(cands: Option<&'a Vec<[DVec3; NUM_JOINTS]>>, g: &[DVec3; NUM_JOINTS]) -> Option<(f64, &'a [DVec3; NUM_JOINTS])> {
    cands?
        .iter()
        .map(|p| (p.iter().zip(g).map(|(a, b)| (*a - *b).length()).sum::<f64>() / NUM_JOINTS as f64, p))
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

fn endpoint(j: &[DVec3; NUM_JOINTS], e: Endpoint) -> DVec3 {
    match e {
        Endpoint::Joint(i) => j[i],
        Endpoint::MidHip => (j[crate::model::body::R_HIP] + j[crate::model::body::L_HIP]) * 0.5,
    }
}

#[derive(Default)]
struct Counts {
    frames: usize,
    missed: usize,
    strict: [usize; 6],
    mean: [usize; 6],
    total: [usize; 6],
    err_sum: f64,
    err_n: usize,
}

fn scores(correct: &[usize; 6], total: &[usize; 6]) -> PartScores {
    let pct = |i: usize| if total[i] > 0 { 100.0 * correct[i] as f64 / total[i] as f64 } else { 0.0 };
    let all = 100.0 * correct.iter().sum::<usize>() as f64 / total.iter().sum::<usize>().max(1) as f64;
    PartScores { head: pct(0), torso: pct(1), upper_arm: pct(2), forearm: pct(3), thigh: pct(4), shin: pct(5), all }
}

/// Score `poses` against `gt` on the frames `frames` selects (all GT frames when `None`),
/// for the actors in `actor_ids` (every actor when `None`).
pub fn evaluate(gt: &GroundTruth, poses: &[PoseFrame], frames: Option<(usize, usize)>, actor_ids: Option<&[usize]>) -> Evaluation {
    let by_frame = poses_by_frame(poses);
    let mut counts: BTreeMap<usize, Counts> = BTreeMap::new();
    let mut n_frames = 0;
    for gf in &gt.frames {
        if frames.is_some_and(|(a, b)| gf.frame < a || gf.frame > b) {
            continue;
        }
        n_frames += 1;
        for actor in &gf.actors {
            if actor_ids.is_some_and(|ids| !ids.contains(&actor.id)) {
                continue;
            }
            let g = actor.joints_m.map(DVec3::from);
            let c = counts.entry(actor.id).or_default();
            c.frames += 1;
            let best = nearest(by_frame.get(&gf.frame), &g);
            for &(a, b, group) in &PCP_PARTS {
                c.total[group as usize] += 1;
                let Some((_, p)) = best else { continue };
                let len = (endpoint(&g, a) - endpoint(&g, b)).length();
                let ea = (endpoint(p, a) - endpoint(&g, a)).length();
                let eb = (endpoint(p, b) - endpoint(&g, b)).length();
                if ea <= ALPHA * len && eb <= ALPHA * len {
                    c.strict[group as usize] += 1;
                }
                if (ea + eb) / 2.0 <= ALPHA * len {
                    c.mean[group as usize] += 1;
                }
            }
            match best {
                Some((e, _)) => {
                    c.err_sum += e;
                    c.err_n += 1;
                }
                None => c.missed += 1,
            }
        }
    }
    let actors: Vec<ActorScore> = counts
        .iter()
        .map(|(&id, c)| ActorScore {
            id,
            frames: c.frames,
            missed_frames: c.missed,
            strict: scores(&c.strict, &c.total),
            mean_endpoint: scores(&c.mean, &c.total),
            mpjpe_m: if c.err_n > 0 { c.err_sum / c.err_n as f64 } else { f64::NAN },
        })
        .collect();
    let n = actors.len().max(1) as f64;
    let w: f64 = actors.iter().map(|a| a.frames as f64).sum::<f64>().max(1.0);
    let (es, en): (f64, usize) = counts.values().fold((0.0, 0), |acc, c| (acc.0 + c.err_sum, acc.1 + c.err_n));
    Evaluation {
        strict_average: actors.iter().map(|a| a.strict.all).sum::<f64>() / n,
        mean_endpoint_average: actors.iter().map(|a| a.mean_endpoint.all).sum::<f64>() / n,
        strict_weighted: actors.iter().map(|a| a.strict.all * a.frames as f64).sum::<f64>() / w,
        mean_endpoint_weighted: actors.iter().map(|a| a.mean_endpoint.all * a.frames as f64).sum::<f64>() / w,
        mpjpe_m: if en > 0 { es / en as f64 } else { f64::NAN },
        actors,
        frames: n_frames,
    }
}

/// The poses with `offset[j]` added to joint j (for the head/neck conventions).
fn with_offsets(poses: &[PoseFrame], offset: &[[f64; 3]; NUM_JOINTS]) -> Vec<PoseFrame> {
    poses
        .iter()
        .map(|p| {
            let mut q = p.clone();
            for (j, o) in offset.iter().enumerate() {
                for k in 0..3 {
                    q.joints[j][k] += o[k] as f32;
                }
            }
            q
        })
        .collect()
}

/// The paper's convention on the detected head joints: both raised by `dz` metres along z (10 cm
/// in the paper).
fn head_shift(dz: f64) -> [[f64; 3]; NUM_JOINTS] {
    let mut o = [[0.0; 3]; NUM_JOINTS];
    o[crate::model::body::NECK] = [0.0, 0.0, dz];
    o[crate::model::body::HEAD_TOP] = [0.0, 0.0, dz];
    o
}

/// The mean offset (ground truth - estimate) of `joints`, over the actor-frames of `frames`
/// matched as in `evaluate`: a head/neck convention learned from data.
fn learn_offsets(gt: &GroundTruth, poses: &[PoseFrame], frames: (usize, usize), joints: &[usize]) -> [[f64; 3]; NUM_JOINTS] {
    let mut sum = [[0.0f64; 3]; NUM_JOINTS];
    let mut n = 0usize;
    let by_frame = poses_by_frame(poses);
    for gf in gt.frames.iter().filter(|f| f.frame >= frames.0 && f.frame <= frames.1) {
        for a in &gf.actors {
            let g = a.joints_m.map(DVec3::from);
            let Some((_, p)) = nearest(by_frame.get(&gf.frame), &g) else { continue };
            n += 1;
            for &j in joints {
                for k in 0..3 {
                    sum[j][k] += g[j][k] - p[j][k];
                }
            }
        }
    }
    let mut o = [[0.0; 3]; NUM_JOINTS];
    if n > 0 {
        for &j in joints {
            o[j] = sum[j].map(|v| v / n as f64);
        }
    }
    o
}

/// The paper's Table I layout, for one PCP variant.
pub fn table(e: &Evaluation, strict: bool) -> String {
    let mut s = format!("  {:<8}{:>8}{:>8}{:>10}{:>9}{:>8}{:>8}{:>8}\n", "", "Head", "Torso", "UpperArm", "Forearm", "Thigh", "Shin", "All");
    for a in &e.actors {
        let p = if strict { &a.strict } else { &a.mean_endpoint };
        let g = p.groups();
        s.push_str(&format!("  Actor{:<3}{:>8.2}{:>8.2}{:>10.2}{:>9.2}{:>8.2}{:>8.2}{:>8.2}   ({} frames)\n", a.id + 1, g[0], g[1], g[2], g[3], g[4], g[5], p.all, a.frames));
    }
    let (avg, w) = if strict { (e.strict_average, e.strict_weighted) } else { (e.mean_endpoint_average, e.mean_endpoint_weighted) };
    s.push_str(&format!("  Average over actors {avg:.2}   (weighted by frames: {w:.2})\n"));
    s
}

/// Scores of one reconstruction, actors 1-3 (ids 0-2), on the frames `range` (inclusive):
/// `written`, the poses as posefuse writes them (their head joints from the head rule,
/// `head`); `learned`, with a head/neck offset learned two-fold on disjoint halves of the
/// frames; `paper`, the paper's convention: the detected neck and head centre (the rule undone)
/// raised by `paper_dz` metres along z, when given.
pub struct Scored {
    pub written: Evaluation,
    pub learned: Evaluation,
    pub paper: Option<Evaluation>,
    pub learned_offsets: [[f64; 3]; 2],
}

pub fn score(gt: &GroundTruth, poses: &[PoseFrame], range: (usize, usize), paper_dz: Option<f64>) -> Scored {
    let actors: &[usize] = &[0, 1, 2];
    let written = evaluate(gt, poses, Some(range), Some(actors));
    let paper = paper_dz.map(|dz| {
        let detected: Vec<PoseFrame> = poses
            .iter()
            .map(|p| {
                let mut q = p.clone();
                crate::head::to_detected(&mut q.joints);
                q
            })
            .collect();
        evaluate(gt, &with_offsets(&detected, &head_shift(dz)), Some(range), Some(actors))
    });
    // Learned head/neck offsets, two-fold: each half of the scored frames is adjusted with the
    // offset learned on the other half, so no frame is scored with an offset fitted to it.
    let mid = (range.0 + range.1) / 2;
    let (a, b) = ((range.0, mid), (mid + 1, range.1));
    let joints = [crate::model::body::NECK, crate::model::body::HEAD_TOP];
    let (oa, ob) = (learn_offsets(gt, poses, b, &joints), learn_offsets(gt, poses, a, &joints));
    let adjusted: Vec<_> = poses
        .iter()
        .map(|p| {
            let o = if p.frame <= mid { &oa } else { &ob };
            with_offsets(std::slice::from_ref(p), o).remove(0)
        })
        .collect();
    let learned = evaluate(gt, &adjusted, Some(range), Some(actors));
    let mean = |j: usize| std::array::from_fn(|k| (oa[j][k] + ob[j][k]) / 2.0);
    Scored { written, learned, paper, learned_offsets: [mean(joints[0]), mean(joints[1])] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::scene::{GtActor, GtFrame};

    fn gt_pose(shift: f64) -> [[f64; 3]; NUM_JOINTS] {
        std::array::from_fn(|j| [j as f64 * 0.1 + shift, (j % 3) as f64 * 0.2, 0.1 * j as f64])
    }

    #[test]
    fn perfect_poses_score_100_and_missing_ones_0() {
        let gt = GroundTruth {
            frames: (0..4).map(|f| GtFrame { frame: f, actors: vec![GtActor { id: 0, joints_m: gt_pose(0.0) }, GtActor { id: 1, joints_m: gt_pose(5.0) }] }).collect(),
        };
        let poses: Vec<PoseFrame> = (0..4)
            .map(|f| PoseFrame { person: 7, frame: f, joints: gt_pose(0.0).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32, 1.0]), views: [2; NUM_JOINTS] })
            .collect();
        let e = evaluate(&gt, &poses, None, None);
        // Actor 0 is matched exactly; actor 1 is matched to the same estimate, 5 m away.
        assert!((e.actors[0].strict.all - 100.0).abs() < 1e-9);
        assert!(e.actors[0].mpjpe_m < 1e-6);
        assert_eq!(e.actors[1].mean_endpoint.all, 0.0);
        assert!((e.mean_endpoint_average - 50.0).abs() < 1e-9);
        let none = evaluate(&gt, &[], Some((1, 2)), Some(&[0]));
        assert_eq!(none.frames, 2);
        assert_eq!(none.actors[0].missed_frames, 2);
        assert_eq!(none.actors[0].strict.all, 0.0);
    }
}
