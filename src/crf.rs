//! The CRF of the paper, in one place: which factors exist, their parameters and formulas, and
//! the factor graph over (person-frame, joint) variables that the engines run on.

use crate::associate::PersonFrame;
use crate::model::body::{LR_PAIRS, NUM_JOINTS};
use crate::error::Error;
use serde::{Deserialize, Serialize};

/// Which factors are on (the paper's Table II rows, and the limb factors').
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Factors {
    /// Data term only: the argmax of the data term, no BP (paper: "Data").
    Data,
    /// Data + temporal.
    Temporal,
    /// Data + collision.
    Collision,
    /// Data + limb (the bones' lengths, `skeleton`).
    Limb,
    /// Data + temporal + collision + limb.
    All,
}

impl Factors {
    pub fn temporal(self) -> bool {
        matches!(self, Factors::Temporal | Factors::All)
    }
    pub fn collision(self) -> bool {
        matches!(self, Factors::Collision | Factors::All)
    }
    pub fn limb(self) -> bool {
        matches!(self, Factors::Limb | Factors::All)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// The paper's forward-then-backward pass over the whole clip, on pairs of frames: each
    /// joint's temporal chain solved exactly, every iteration.
    Sweep,
    /// The chains cut into blocks of `block_factors` factors, all solved at once (more
    /// parallel work, shorter sequential loops on the GPU), the blocks of a chain exchanging
    /// messages on their shared pair of frames once an iteration.
    Parallel,
    /// Every factor message from the previous iteration's messages, no damping (the graph of
    /// `shared/bench`'s reference figures).
    Flooding,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CrfParams {
    pub factors: Factors,
    pub schedule: Schedule,
    pub iterations: usize,
    /// f_temp = exp(-r^p / (2 sigma^2)), r = |s[t] - (s[t-1] + s[t+1]) / 2| in metres.
    pub temporal_sigma_m: f32,
    /// The exponent p: 2 (a Gaussian on the constant-velocity residual) or 1 (the paper's
    /// formula read literally).
    pub temporal_power: u32,
    /// f_col = 1 / (1 + exp(k (c - d))): c in metres is where it reaches 1/2.
    pub collision_centre_m: f32,
    /// k, per metre: how sharp the step from 0 (joints coincide) to 1 (far apart) is.
    pub collision_sharpness_per_m: f32,
    /// The data term is floored at this, so that no state has probability 0.
    pub data_floor: f32,
    /// Message damping in the log domain, for the sweep and parallel schedules (flooding
    /// runs undamped). 0 by default: the chain blocks converge without it.
    pub damping: f32,
    /// Temporal factors per block of the parallel schedule (`Graph::temporal_blocks`).
    pub block_factors: usize,
    /// Limb factors, log f = -(d - L)^2 / (2 sigma^2) with L the person's own length of the bone
    /// (`skeleton`): sigma of the limbs (shins, thighs, forearms, upper arms), metres ...
    pub limb_sigma_m: f32,
    /// ... and of the torso and head links, which bend and twist.
    pub torso_sigma_m: f32,
    /// The most a limb factor takes off (nats): a length that is wrong (a bone estimated on a
    /// mixture of frames) cannot outweigh a data term that places both joints. Not where
    /// `limb_cap` lifts it (a joint no view saw, a torso link from a one-view joint).
    pub limb_cap_nats: f32,
    /// Rounds of limb messages after each collision update (a round moves evidence one bone
    /// along the skeleton).
    pub limb_rounds: usize,
    /// Shin factors: k, nats per m^2, of k (h - knee's height above the ankle)^2 where that
    /// height along the world's up is below h = `SHIN_RISE_MARGIN_M` (within the cap; 0: off).
    /// A ray meets the sphere of a shin's length about the knee twice, on the floor and at knee
    /// height in front: for an ankle one view saw, nothing else tells them apart.
    pub shin_rise_coef: f32,
}

/// The cap of a limb factor one of whose joints no view saw (`Window::limb_bones`): none.
/// The cap lets a joint's evidence outweigh a wrong length; such a joint has no evidence, and
/// capped, its bone lost to the temporal term wherever a path of hypotheses off the bone's
/// length was smoother (Panoptic 1200..1818, a seated man's hidden shanks: std 133 / 105 mm
/// capped, 37 / 40 without).
pub const UNSEEN_LIMB_CAP_NATS: f32 = f32::MAX;

/// The cap of the limb factor of `bone` (`skeleton::BONES`) whose joints `views_a` and
/// `views_b` views saw: `UNSEEN_LIMB_CAP_NATS` where a joint no view saw, and where a torso
/// link joins a joint one view saw to one two or more triangulated; else `cap`. The torso
/// barely changes its lengths, and a one-view joint's data term places it only along its ray:
/// capped, a shoulder one view saw slid along that ray, its flank to a hip three views placed
/// from 0.59 to 0.98 m, the upper arm to 2.8x its median (Shelf 511-512); with its flank
/// uncapped 1.98x. Limbs keep the cap there: lifted for them too, Panoptic's worst bone moved
/// elsewhere (docs/DESIGN.md, "Factors and their defaults").
pub fn limb_cap(bone: &crate::model::skeleton::Bone, views_a: usize, views_b: usize, cap: f32) -> f32 {
    let torso_on_a_ray = bone.kind == crate::model::skeleton::BoneKind::Torso && views_a.min(views_b) == 1 && views_a.max(views_b) >= 2;
    if views_a == 0 || views_b == 0 || torso_on_a_ray { UNSEEN_LIMB_CAP_NATS } else { cap }
}

/// The knee's least height above its ankle, metres, before the shin's rise term counts.
pub const SHIN_RISE_MARGIN_M: f64 = 0.1;

impl Default for CrfParams {
    fn default() -> Self {
        CrfParams {
            factors: Factors::All,
            schedule: Schedule::Parallel,
            iterations: 5,
            // Chosen by measurement over the paper's 2 cm: docs/DESIGN.md.
            temporal_sigma_m: 0.05,
            temporal_power: 2,
            collision_centre_m: 0.10,
            collision_sharpness_per_m: 100.0,
            data_floor: 1e-3,
            damping: 0.0,
            block_factors: 16,
            // Chosen by measurement: docs/DESIGN.md.
            limb_sigma_m: 0.04,
            torso_sigma_m: 0.05,
            limb_cap_nats: 4.0,
            limb_rounds: 1,
            shin_rise_coef: 200.0,
        }
    }
}

impl CrfParams {
    pub fn check(&self) -> Result<(), Error> {
        let bad = |m: String| Err(Error::Config(m));
        // Below a millimetre the factor is sharper than any spacing of hypotheses (at 1e-19 m
        // its coefficient overflows f32); beyond 10 m it says nothing.
        if !(self.temporal_sigma_m.is_finite() && (0.001..=10.0).contains(&self.temporal_sigma_m)) {
            return bad(format!("--temporal-sigma must be between 0.001 and 10 metres, got {}", self.temporal_sigma_m));
        }
        if !matches!(self.temporal_power, 1 | 2) {
            return bad(format!("--temporal-power must be 1 or 2, got {}", self.temporal_power));
        }
        if !(self.collision_centre_m.is_finite() && self.collision_sharpness_per_m.is_finite() && self.collision_sharpness_per_m > 0.0) {
            return bad("--collision-centre and --collision-sharpness must be finite, the sharpness positive".into());
        }
        if !(self.data_floor > 0.0 && self.data_floor < 1.0) {
            return bad(format!("--data-floor must be in (0, 1), got {}", self.data_floor));
        }
        if !(0.0..1.0).contains(&self.damping) {
            return bad(format!("--damping must be in [0, 1), got {}", self.damping));
        }
        if self.block_factors == 0 {
            return bad("--block must be at least 1 temporal factor".into());
        }
        if self.iterations > 1000 {
            return bad(format!("--iterations {} is more than 1000", self.iterations));
        }
        for (name, v) in [("--limb-sigma", self.limb_sigma_m), ("--torso-sigma", self.torso_sigma_m)] {
            if !(v.is_finite() && (0.001..=1.0).contains(&v)) {
                return bad(format!("{name} must be between 0.001 and 1 metres, got {v}"));
            }
        }
        if !(self.shin_rise_coef.is_finite() && self.shin_rise_coef >= 0.0) {
            return bad(format!("--shin-rise must be a number of nats per square metre, 0 or more, got {}", self.shin_rise_coef));
        }
        if !(self.limb_cap_nats.is_finite() && self.limb_cap_nats > 0.0) {
            return bad(format!("--limb-cap must be a positive number of nats, got {}", self.limb_cap_nats));
        }
        if self.limb_rounds > 100 {
            return bad(format!("--limb-rounds {} is more than 100", self.limb_rounds));
        }
        Ok(())
    }

    /// Temporal factors per block: a whole chain for the sweep schedule, `block_factors` for
    /// the parallel one (flooding uses no blocks).
    pub fn block_factors(&self) -> usize {
        match self.schedule {
            Schedule::Sweep => usize::MAX,
            _ => self.block_factors,
        }
    }

    pub fn effective_damping(&self) -> f32 {
        if self.schedule == Schedule::Flooding { 0.0 } else { self.damping }
    }

    /// Log of the temporal factor: -coef * r^p.
    pub fn temporal_coef(&self) -> f32 {
        1.0 / (2.0 * self.temporal_sigma_m * self.temporal_sigma_m)
    }

    /// Log of a limb factor of `bone`: -coef * (d - L)^2.
    pub fn limb_coef(&self, bone: &crate::model::skeleton::Bone) -> f32 {
        let sigma = match bone.kind {
            crate::model::skeleton::BoneKind::Limb => self.limb_sigma_m,
            crate::model::skeleton::BoneKind::Torso => self.torso_sigma_m,
        };
        1.0 / (2.0 * sigma * sigma)
    }
}

/// Where the factors' messages live: one buffer of slots of M floats, temporal factor f sending
/// slot 3f + role (role 0: t-1, 1: t, 2: t+1); collision factor g slot 3 * n_temporal + 2g +
/// role (role 0: right joint, 1: left joint); limb factor l slot 3 * n_temporal + 2 *
/// n_collision + 2l + role (role 0: the bone's first joint, 1: its second). The layout's one
/// statement: the graph's incoming slots, the chain blocks' and the kernels' `slot_base` all
/// come from it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlotLayout {
    pub temporal: usize,
    pub collision: usize,
    pub limb: usize,
}

impl SlotLayout {
    pub fn temporal(&self, f: usize, role: usize) -> usize {
        3 * f + role
    }
    /// The first collision slot (the end of the temporal ones).
    pub fn collision_base(&self) -> usize {
        3 * self.temporal
    }
    pub fn collision(&self, g: usize, role: usize) -> usize {
        self.collision_base() + 2 * g + role
    }
    /// The first limb slot.
    pub fn limb_base(&self) -> usize {
        self.collision_base() + 2 * self.collision
    }
    pub fn limb(&self, l: usize, role: usize) -> usize {
        self.limb_base() + 2 * l + role
    }
    pub fn total(&self) -> usize {
        self.limb_base() + 2 * self.limb
    }
}

/// The factor graph. Variable v = pf * NUM_JOINTS + joint, person-frames sorted by frame, so
/// the variables of a range of frames are contiguous; its messages are laid out by
/// `SlotLayout`.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    pub m: usize,
    pub num_vars: usize,
    /// Variables of each temporal factor (t-1, t, t+1), sorted by the frame of t.
    pub temporal: Vec<[u32; 3]>,
    /// Variables of each collision factor (right, left).
    pub collision: Vec<[u32; 2]>,
    /// Variables of each limb factor (`skeleton::BONES[bone].a`, `.b`), and its entry in the
    /// table of bone lengths: person * NUM_BONES + bone.
    pub limb: Vec<[u32; 2]>,
    pub limb_bone: Vec<u32>,
    /// Incoming message slots per variable (`NO_SLOT` where unused).
    pub incoming: Vec<[u32; MAX_FACTORS_PER_VAR]>,
    /// First variable of each frame (relative frame index), len frames + 1.
    pub frame_vars: Vec<usize>,
}

pub const NO_SLOT: u32 = u32::MAX;

/// Factors one variable takes part in, at most: three temporal roles, a collision factor, and
/// four bones (the neck's: head link, two shoulder links; a hip's: thigh, flank, pelvis).
pub const MAX_FACTORS_PER_VAR: usize = 8;

/// The temporal chains (consecutive temporal factors of one person's joint) cut into blocks of
/// consecutive factors, which the chain kernel (`shaders/chain.wgsl`) solves exactly by
/// forward-backward on pairs of frames. A block of b factors has b + 2 variables in time
/// order. Consecutive blocks of a chain share two variables (the pair their border factors
/// have in common): the later block owns them (writes their messages), and the two exchange
/// messages on the pair's M^2 states (separators), so a chain cut into blocks is still a tree.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Blocks {
    /// [first entry in `vars`, number of variables, left neighbour, right neighbour] per block
    /// (`NO_BLOCK` at a chain's ends).
    pub blocks: Vec<[u32; 4]>,
    /// [variable, message slot of its owner's message] of each block's variables, block after
    /// block: a factor's role-0 slot for a block's first variable, each factor's role-1 slot for
    /// its middle one, the last factor's role-2 slot for the last. The blocks' other slots stay
    /// uniform (never written after the reset).
    pub vars: Vec<[u32; 2]>,
    /// The most variables in one block.
    pub max_vars: usize,
    /// Blocks [0, left_start) are of right or unpaired joints, the rest of left joints (the
    /// second member of a collision factor): the schedule updates the two sides in turn.
    pub left_start: usize,
}

pub const NO_BLOCK: u32 = u32::MAX;

/// Which joints' temporal blocks a chain update covers: the right and unpaired ones, or the
/// left ones (the schedule updates the two in turn, collision between).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Right,
    Left,
}

impl Blocks {
    /// The blocks of `side`.
    pub fn side(&self, side: Side) -> std::ops::Range<usize> {
        match side {
            Side::Right => 0..self.left_start,
            Side::Left => self.left_start..self.blocks.len(),
        }
    }

    /// The blocks as one u32 table, as `shaders/chain.wgsl` reads it: block b's four entries
    /// at 4b (`blocks`), then every variable entry's two (`vars`), variable i of the block whose
    /// first entry is `first` at `table_var(first, i)`.
    pub fn table(&self) -> Vec<u32> {
        self.blocks.iter().flatten().chain(self.vars.iter().flatten()).copied().collect()
    }

    /// Where variable i of a block (first entry `first`) starts in `table`: chain.wgsl's
    /// `var_entry`.
    pub fn table_var(&self, first: usize, i: usize) -> usize {
        4 * self.blocks.len() + 2 * (first + i)
    }
}

impl Graph {
    pub fn slots(&self) -> SlotLayout {
        SlotLayout { temporal: self.temporal.len(), collision: self.collision.len(), limb: self.limb.len() }
    }
    pub fn num_slots(&self) -> usize {
        self.slots().total()
    }

    /// The temporal chains cut into blocks of at most `max_factors` factors (at least 1).
    pub fn temporal_blocks(&self, max_factors: usize) -> Blocks {
        let t = &self.temporal;
        // A factor's successor in its chain has its (middle, next) as (prev, middle).
        let by_head: std::collections::HashMap<(u32, u32), usize> = t.iter().enumerate().map(|(f, v)| ((v[0], v[1]), f)).collect();
        let has_pred: std::collections::HashSet<(u32, u32)> = t.iter().map(|v| (v[1], v[2])).collect();
        let left: std::collections::HashSet<u32> = self.collision.iter().map(|g| g[1]).collect();
        let mut chains: Vec<Vec<usize>> = Vec::new();
        let mut seen = vec![false; t.len()];
        // Chains from their first factors; then, for a graph not built from frames (tests
        // build such), any factor left over starts its own, and no factor is taken twice.
        let starts: Vec<usize> = (0..t.len()).filter(|&f| !has_pred.contains(&(t[f][0], t[f][1]))).chain(0..t.len()).collect();
        for start in starts {
            if seen[start] {
                continue;
            }
            seen[start] = true;
            let mut chain = vec![start];
            while let Some(&next) = by_head.get(&(t[*chain.last().unwrap()][1], t[*chain.last().unwrap()][2])) {
                if std::mem::replace(&mut seen[next], true) {
                    break;
                }
                chain.push(next);
            }
            chains.push(chain);
        }
        // Stable: right and unpaired joints first, in order of their first factor.
        chains.sort_by_key(|c| left.contains(&t[c[0]][1]));
        let mut out = Blocks::default();
        let slot = |f: usize, role: usize| self.slots().temporal(f, role) as u32;
        for chain in &chains {
            let runs: Vec<&[usize]> = chain.chunks(max_factors.max(1)).collect();
            let first_block = out.blocks.len() as u32;
            for (k, run) in runs.iter().enumerate() {
                let first = out.vars.len() as u32;
                out.vars.push([t[run[0]][0], slot(run[0], 0)]);
                out.vars.extend(run.iter().map(|&f| [t[f][1], slot(f, 1)]));
                let last = run[run.len() - 1];
                out.vars.push([t[last][2], slot(last, 2)]);
                let n = out.vars.len();
                if let Some(next) = runs.get(k + 1) {
                    // The next block owns the shared pair: its first factor's role-0, role-1 slots.
                    out.vars[n - 2][1] = slot(next[0], 0);
                    out.vars[n - 1][1] = slot(next[0], 1);
                }
                let id = first_block + k as u32;
                let left_n = if k == 0 { NO_BLOCK } else { id - 1 };
                let right_n = if k + 1 == runs.len() { NO_BLOCK } else { id + 1 };
                out.blocks.push([first, run.len() as u32 + 2, left_n, right_n]);
                out.max_vars = out.max_vars.max(run.len() + 2);
            }
        }
        out.left_start = chains.iter().take_while(|c| !left.contains(&t[c[0]][1])).map(|c| c.len().div_ceil(max_factors.max(1))).sum();
        out
    }

    /// The graph of the 14-joint body model, with its bones.
    pub fn build(pfs: &[PersonFrame], frames: usize, m: usize, factors: Factors) -> Graph {
        let bones: Vec<(usize, usize)> = crate::model::skeleton::BONES.iter().map(|b| (b.a, b.b)).collect();
        Graph::build_with(pfs, frames, m, factors, NUM_JOINTS, &LR_PAIRS, &bones)
    }

    /// The graph for `joints` joints per person-frame with collision factors on `pairs` and limb
    /// factors on `bones` (bone k's length entry: person * bones.len() + k).
    pub fn build_with(pfs: &[PersonFrame], frames: usize, m: usize, factors: Factors, joints: usize, pairs: &[(usize, usize)], bones: &[(usize, usize)]) -> Graph {
        let j_n = joints;
        let num_vars = pfs.len() * j_n;
        let mut frame_vars = vec![0usize; frames + 1];
        for pf in pfs {
            frame_vars[pf.frame + 1] += j_n;
        }
        for f in 0..frames {
            frame_vars[f + 1] += frame_vars[f];
        }
        let index: std::collections::HashMap<(usize, usize), usize> = pfs.iter().enumerate().map(|(i, pf)| ((pf.person, pf.frame), i)).collect();
        let mut temporal = Vec::new();
        if factors.temporal() {
            for (i, pf) in pfs.iter().enumerate() {
                if pf.frame == 0 {
                    continue;
                }
                let (Some(&prev), Some(&next)) = (index.get(&(pf.person, pf.frame - 1)), index.get(&(pf.person, pf.frame + 1))) else { continue };
                for j in 0..j_n {
                    temporal.push([(prev * j_n + j) as u32, (i * j_n + j) as u32, (next * j_n + j) as u32]);
                }
            }
        }
        let mut collision = Vec::new();
        if factors.collision() {
            for i in 0..pfs.len() {
                for &(r, l) in pairs {
                    collision.push([(i * j_n + r) as u32, (i * j_n + l) as u32]);
                }
            }
        }
        let (mut limb, mut limb_bone) = (Vec::new(), Vec::new());
        if factors.limb() {
            for (i, pf) in pfs.iter().enumerate() {
                for (k, &(a, b)) in bones.iter().enumerate() {
                    limb.push([(i * j_n + a) as u32, (i * j_n + b) as u32]);
                    limb_bone.push((pf.person * bones.len() + k) as u32);
                }
            }
        }
        let mut incoming = vec![[NO_SLOT; MAX_FACTORS_PER_VAR]; num_vars];
        let mut add = |v: u32, slot: usize| {
            let s = incoming[v as usize].iter_mut().find(|s| **s == NO_SLOT).expect("at most MAX_FACTORS_PER_VAR factors per variable");
            *s = slot as u32;
        };
        let slots = SlotLayout { temporal: temporal.len(), collision: collision.len(), limb: limb.len() };
        for (f, vars) in temporal.iter().enumerate() {
            for (role, &v) in vars.iter().enumerate() {
                add(v, slots.temporal(f, role));
            }
        }
        for (g, vars) in collision.iter().enumerate() {
            for (role, &v) in vars.iter().enumerate() {
                add(v, slots.collision(g, role));
            }
        }
        for (l, vars) in limb.iter().enumerate() {
            for (role, &v) in vars.iter().enumerate() {
                add(v, slots.limb(l, role));
            }
        }
        Graph { m, num_vars, temporal, collision, limb, limb_bone, incoming, frame_vars }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_is_lifted_for_unseen_joints_and_torso_links_to_a_ray() {
        use crate::model::skeleton::{BONES, bone_between};
        use crate::model::body::*;
        let bone = |a, b| &BONES[bone_between(a, b).unwrap()];
        let (flank, thigh) = (bone(R_SHOULDER, R_HIP), bone(R_HIP, R_KNEE));
        for b in [flank, thigh] {
            assert_eq!(limb_cap(b, 0, 3, 4.0), UNSEEN_LIMB_CAP_NATS, "{}", b.name);
            assert_eq!(limb_cap(b, 2, 0, 4.0), UNSEEN_LIMB_CAP_NATS, "{}", b.name);
            assert_eq!(limb_cap(b, 2, 3, 4.0), 4.0, "{}", b.name);
            assert_eq!(limb_cap(b, 1, 1, 4.0), 4.0, "{}", b.name);
        }
        // A one-view joint on a triangulated one: the torso link uncapped, the limb capped.
        assert_eq!(limb_cap(flank, 1, 3, 4.0), UNSEEN_LIMB_CAP_NATS);
        assert_eq!(limb_cap(flank, 2, 1, 4.0), UNSEEN_LIMB_CAP_NATS);
        assert_eq!(limb_cap(thigh, 1, 3, 4.0), 4.0);
    }

    /// Blocks cover every temporal factor once; each variable of a chain gets exactly one owner
    /// (one written slot), the slot of one of its own factors; neighbours point at each other
    /// and share their border pair.
    #[test]
    fn temporal_blocks_partition_the_chains() {
        // Two people, 23 frames, the second missing at frame 10: chains of 21, 8 and 10 factors.
        let pfs: Vec<PersonFrame> =
            (0..23).flat_map(|frame| (0..2).map(move |person| PersonFrame { person, frame, views: Vec::new() })).filter(|pf| !(pf.person == 1 && pf.frame == 10)).collect();
        let graph = Graph::build_with(&pfs, 23, 8, Factors::All, 3, &[(1, 2)], &[(0, 1)]);
        for max in [1, 4, usize::MAX] {
            // The GPU's flattened table reads back as the blocks and their variables.
            let b = graph.temporal_blocks(max);
            let table = b.table();
            for (k, block) in b.blocks.iter().enumerate() {
                assert_eq!(&table[4 * k..4 * k + 4], block);
                for i in 0..block[1] as usize {
                    let at = b.table_var(block[0] as usize, i);
                    assert_eq!([table[at], table[at + 1]], b.vars[block[0] as usize + i]);
                }
            }
            let b = graph.temporal_blocks(max);
            let factors: usize = b.blocks.iter().map(|k| k[1] as usize - 2).sum();
            assert_eq!(factors, graph.temporal.len(), "every factor in one block");
            let mut owner = vec![0; graph.num_vars];
            for (id, &[first, n, left, right]) in b.blocks.iter().enumerate() {
                assert!(n as usize <= max.saturating_add(2) && n >= 3);
                let vars = &b.vars[first as usize..(first + n) as usize];
                let owned = if right == NO_BLOCK { n as usize } else { n as usize - 2 };
                for &[v, slot] in &vars[..owned] {
                    owner[v as usize] += 1;
                    assert!(graph.incoming[v as usize].contains(&slot), "slot {slot} is not one of variable {v}'s");
                }
                if left != NO_BLOCK {
                    assert_eq!(b.blocks[left as usize][3], id as u32);
                }
                if right != NO_BLOCK {
                    let r = b.blocks[right as usize];
                    assert_eq!(r[2], id as u32);
                    assert_eq!(b.vars[r[0] as usize][0], vars[n as usize - 2][0]);
                    assert_eq!(b.vars[r[0] as usize + 1][0], vars[n as usize - 1][0]);
                }
            }
            let in_chains: std::collections::HashSet<u32> = graph.temporal.iter().flatten().copied().collect();
            for v in 0..graph.num_vars {
                assert_eq!(owner[v], usize::from(in_chains.contains(&(v as u32))), "variable {v}, blocks of {max}");
            }
            assert!(b.left_start > 0 && b.left_start < b.blocks.len());
        }
    }
}
