//! A piece of a track: one identity's poses as the windows give it, and what the tracker
//! needs to know of it: where it is at each frame, where it starts and ends and how it is
//! moving there, whether its frames look like a person, and its bones.

use crate::eval::motion::median;
use crate::model::body::{L_HIP, L_SHOULDER, NUM_JOINTS, R_HIP, R_SHOULDER};
use crate::poses::PoseFrame;
use crate::model::skeleton::{BONES, BoneKind, NUM_BONES, STATURE_M};
use glam::DVec3;

/// Seconds at each end of a piece over which its position and velocity there are fitted.
const END_S: f64 = 0.3;
/// A fitted velocity is held to this: a person's torso does not move faster, a fit over a few
/// poor frames at a piece's end may.
pub const MAX_SPEED_M_S: f64 = 3.0;
/// A torso centre this far from the line fitted at a piece's end is an outlier (`fit`): a
/// walking torso sways a few centimetres about it.
const OUTLIER_M: f64 = 0.15;
/// A limb (shin, thigh, forearm, upper arm) is a person's when its length is within
/// [1 / BONE_BAND, BONE_BAND] of its share of a `STATURE_M` stature: statures from 1.1 to 2.7 m
/// for a body of average proportions; a pose made of two people's joints is far outside.
const BONE_BAND: f64 = 1.6;
/// A frame is seen when at least this many of its joints were seen by two or more cameras.
const SEEN_JOINTS: usize = NUM_JOINTS / 2;

/// Position and velocity (m, m/s) at one end of a piece.
#[derive(Clone, Copy, Debug)]
pub struct State {
    pub pos: DVec3,
    pub vel: DVec3,
}

/// A bone's length on a piece: the median over the frames where two or more cameras saw both
/// its joints, with its standard error (m).
#[derive(Clone, Copy, Debug)]
pub struct BoneLength {
    pub length: f64,
    pub error: f64,
}

pub struct Piece {
    /// Indices into the poses, in frame order, one per frame.
    pub poses: Vec<usize>,
    pub frames: Vec<usize>,
    pub centres: Vec<DVec3>,
    pub start: State,
    pub end: State,
    pub bones: [Option<BoneLength>; NUM_BONES],
    /// Frames that are seen and whose limbs are a person's.
    pub person_frames: usize,
}

/// The torso's centre: the mean of the hips and shoulders, the joints placed best; of those
/// two or more views saw where at least two are (a person half in view, legs first: the
/// shoulders the priors place say little of where the person is).
pub fn centre(p: &PoseFrame) -> DVec3 {
    let j = |i: usize| DVec3::new(p.joints[i][0] as f64, p.joints[i][1] as f64, p.joints[i][2] as f64);
    let torso = [R_HIP, L_HIP, R_SHOULDER, L_SHOULDER];
    let seen: Vec<usize> = torso.into_iter().filter(|&i| p.views[i] >= 2).collect();
    let used: &[usize] = if seen.len() >= 2 { &seen } else { &torso };
    used.iter().map(|&i| j(i)).sum::<DVec3>() / used.len() as f64
}

fn length(p: &PoseFrame, a: usize, b: usize) -> f64 {
    (0..3).map(|k| (p.joints[a][k] as f64 - p.joints[b][k] as f64).powi(2)).sum::<f64>().sqrt()
}

/// Is `p` seen (`SEEN_JOINTS`) with limbs a person has (`BONE_BAND`)? Only the limbs whose
/// joints two or more cameras saw are judged: the others are the CRF's estimate for a limb the
/// views hide (legs behind a table), not evidence of who is there.
pub fn looks_like_a_person(p: &PoseFrame) -> bool {
    let seen = p.views.iter().filter(|&&v| v >= 2).count() >= SEEN_JOINTS;
    let limbs = BONES.iter().filter(|b| b.kind == BoneKind::Limb && p.views[b.a] >= 2 && p.views[b.b] >= 2).all(|b| {
        let (l, typical) = (length(p, b.a, b.b), b.share * STATURE_M);
        l >= typical / BONE_BAND && l <= typical * BONE_BAND
    });
    seen && limbs
}

/// Least-squares line through the centres of `frames` (time in seconds): the point at `at` and
/// the slope, the slope held to `MAX_SPEED_M_S`. Centres further than `OUTLIER_M` from the first
/// fit are left out of a second: one poor pose at a piece's end (a mixture as the association
/// breaks) would otherwise move both.
fn fit(frames: &[usize], centres: &[DVec3], at: usize, fps: f64) -> State {
    let line = |keep: &dyn Fn(usize) -> bool| {
        let k: Vec<usize> = (0..frames.len()).filter(|&i| keep(i)).collect();
        let n = k.len() as f64;
        let t = |i: usize| (frames[i] as f64 - at as f64) / fps;
        let (tm, cm) = (k.iter().map(|&i| t(i)).sum::<f64>() / n, k.iter().map(|&i| centres[i]).sum::<DVec3>() / n);
        let var: f64 = k.iter().map(|&i| (t(i) - tm).powi(2)).sum();
        let mut vel = if var > 0.0 { k.iter().map(|&i| (centres[i] - cm) * (t(i) - tm)).sum::<DVec3>() / var } else { DVec3::ZERO };
        if vel.length() > MAX_SPEED_M_S {
            vel = vel.normalize() * MAX_SPEED_M_S;
        }
        State { pos: cm - vel * tm, vel }
    };
    let first = line(&|_| true);
    let off = |i: usize| (first.pos + first.vel * ((frames[i] as f64 - at as f64) / fps) - centres[i]).length() > OUTLIER_M;
    let outliers = (0..frames.len()).filter(|&i| off(i)).count();
    if outliers == 0 || frames.len() - outliers < 2 { first } else { line(&|i| !off(i)) }
}

impl Piece {
    /// The piece of `poses[i]` for the indices `idx` (one identity, any order, one per frame).
    pub fn new(poses: &[PoseFrame], mut idx: Vec<usize>, fps: f64) -> Piece {
        idx.sort_by_key(|&i| poses[i].frame);
        let frames: Vec<usize> = idx.iter().map(|&i| poses[i].frame).collect();
        let centres: Vec<DVec3> = idx.iter().map(|&i| centre(&poses[i])).collect();
        let k = ((END_S * fps).round() as usize).clamp(2, 64).min(frames.len());
        let n = frames.len();
        let start = fit(&frames[..k], &centres[..k], frames[0], fps);
        let end = fit(&frames[n - k..], &centres[n - k..], frames[n - 1], fps);
        let bones = std::array::from_fn(|b| {
            let bone = &BONES[b];
            let mut v: Vec<f64> = idx.iter().map(|&i| &poses[i]).filter(|p| p.views[bone.a] >= 2 && p.views[bone.b] >= 2).map(|p| length(p, bone.a, bone.b)).collect();
            if v.len() < crate::model::skeleton::MIN_FRAMES {
                return None;
            }
            let m = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
            // 1.4826 MAD: the spread of a normal; the median's standard error is 1.25 of the
            // mean's.
            let spread = 1.4826 * median(&mut dev);
            Some(BoneLength { length: m, error: 1.25 * spread / (v.len() as f64).sqrt() })
        });
        let person_frames = idx.iter().filter(|&&i| looks_like_a_person(&poses[i])).count();
        Piece { poses: idx, frames, centres, start, end, bones, person_frames }
    }

    pub fn first(&self) -> usize {
        self.frames[0]
    }

    pub fn last(&self) -> usize {
        self.frames[self.frames.len() - 1]
    }

    /// A person's on at least half its frames.
    pub fn is_a_person(&self) -> bool {
        2 * self.person_frames >= self.len()
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }
}
