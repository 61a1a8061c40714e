//! On a tree (one factor), sum-product BP is exact: its beliefs must equal the brute-force
//! marginals. This checks the message arithmetic of both factor kinds, all roles.

use posefuse::bp::engine::{Engine, Problem};
use posefuse::bp::types::LimbBone;
use posefuse::bp::schedule::belief_propagation;
use posefuse::crf::{CrfParams, Factors, Graph, MAX_FACTORS_PER_VAR, NO_SLOT, Schedule};
use posefuse::rng::uniform;

const M: usize = 8;

fn engine_with(graph: &Graph, positions: &[[f32; 4]], unary: &[f32], params: &CrfParams) -> posefuse::bp::cpu::CpuEngine {
    let mut e = posefuse::bp::cpu::CpuEngine::new();
    e.prepare(&Problem { graph, positions, cameras: &[], maps: &[], pf_frames: &[], joint_cams: &[], params }).unwrap();
    e.set_unary(unary).unwrap();
    e
}

fn random_problem(n_vars: usize, seed: u64) -> (Vec<[f32; 4]>, Vec<f32>) {
    let pos = (0..n_vars * M).map(|i| std::array::from_fn(|k| if k < 3 { 0.08 * uniform(seed, &[i as u64, k as u64]) as f32 } else { 0.0 })).collect();
    let unary = (0..n_vars * M).map(|i| -3.0 * uniform(seed, &[i as u64, 9]) as f32).collect();
    (pos, unary)
}

fn marginals(n_vars: usize, joint: impl Fn(&[usize]) -> f64) -> Vec<Vec<f64>> {
    let mut marg = vec![vec![0.0; M]; n_vars];
    let total = M.pow(n_vars as u32);
    for code in 0..total {
        let s: Vec<usize> = (0..n_vars).map(|v| code / M.pow(v as u32) % M).collect();
        let p = joint(&s);
        for v in 0..n_vars {
            marg[v][s[v]] += p;
        }
    }
    for m in &mut marg {
        let z: f64 = m.iter().sum();
        m.iter_mut().for_each(|x| *x /= z);
    }
    marg
}

/// One variable's incoming slots.
fn slots(list: &[u32]) -> [u32; MAX_FACTORS_PER_VAR] {
    std::array::from_fn(|i| list.get(i).copied().unwrap_or(NO_SLOT))
}

fn dist(a: [f32; 4], b: [f32; 4]) -> f64 {
    (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn one_temporal_factor_gives_exact_marginals() {
    for power in [1, 2] {
        let (pos, unary) = random_problem(3, 11 + power as u64);
        let graph = Graph { m: M, num_vars: 3, temporal: vec![[0, 1, 2]], collision: vec![], limb: vec![], limb_bone: vec![], incoming: vec![slots(&[0]), slots(&[1]), slots(&[2])], frame_vars: vec![] };
        let params = CrfParams { factors: Factors::Temporal, schedule: Schedule::Flooding, iterations: 2, temporal_power: power, ..Default::default() };
        let mut e = engine_with(&graph, &pos, &unary, &params);
        belief_propagation(&mut e, &graph, &params).unwrap();
        let b = e.read_beliefs().unwrap();
        let coef = params.temporal_coef() as f64;
        let marg = marginals(3, |s| {
            let mid = pos[M + s[1]];
            let (p, n) = (pos[s[0]], pos[2 * M + s[2]]);
            let pred = [(p[0] + n[0]) / 2.0, (p[1] + n[1]) / 2.0, (p[2] + n[2]) / 2.0, 0.0];
            let r = dist(mid, pred);
            let lf = -coef * if power == 1 { r } else { r * r };
            (lf + unary[s[0]] as f64 + unary[M + s[1]] as f64 + unary[2 * M + s[2]] as f64).exp()
        });
        for v in 0..3 {
            for k in 0..M {
                let got = (b[v * M + k] as f64).exp();
                assert!((got - marg[v][k]).abs() < 2e-5, "power {power}, var {v}, state {k}: {got} vs {}", marg[v][k]);
            }
        }
    }
}

/// The bench's sharp factor (-1250 per metre) over hypotheses spread across 40 cm spans
/// hundreds of nats, so that many of the temporal kernel's scaled inner sums are untrusted (a
/// fifth of the rows, most columns) and some of those redone: every log belief, down to the
/// least likely state, must still be the exact one (f64, brute force). Checked to fail when the
/// kernel keeps the untrusted rows' or columns' scaled values.
#[test]
fn one_sharp_temporal_factor_is_exact_in_the_log_domain() {
    const MS: usize = 32;
    for power in [1, 2] {
        let seed = 21 + power as u64;
        let pos: Vec<[f32; 4]> = (0..3 * MS).map(|i| std::array::from_fn(|k| if k < 3 { 0.4 * uniform(seed, &[i as u64, k as u64]) as f32 } else { 0.0 })).collect();
        let unary: Vec<f32> = (0..3 * MS).map(|i| -150.0 * uniform(seed, &[i as u64, 9]) as f32).collect();
        let graph = Graph { m: MS, num_vars: 3, temporal: vec![[0, 1, 2]], collision: vec![], limb: vec![], limb_bone: vec![], incoming: vec![slots(&[0]), slots(&[1]), slots(&[2])], frame_vars: vec![] };
        let params = CrfParams { factors: Factors::Temporal, schedule: Schedule::Flooding, iterations: 1, temporal_power: power, temporal_sigma_m: 0.02, ..Default::default() };
        let mut e = posefuse::bp::cpu::CpuEngine::new();
        e.prepare(&Problem { graph: &graph, positions: &pos, cameras: &[], maps: &[], pf_frames: &[], joint_cams: &[], params: &params }).unwrap();
        e.set_unary(&unary).unwrap();
        belief_propagation(&mut e, &graph, &params).unwrap();
        let b = e.read_beliefs().unwrap();
        let coef = params.temporal_coef() as f64;
        // log sum over the other two variables, for each state of each variable.
        let mut terms = vec![Vec::new(); 3 * MS];
        for s in 0..MS * MS * MS {
            let st = [s % MS, s / MS % MS, s / (MS * MS)];
            let (p, mid, n) = (pos[st[0]], pos[MS + st[1]], pos[2 * MS + st[2]]);
            let r = (0..3).map(|k| (mid[k] as f64 - (p[k] as f64 + n[k] as f64) / 2.0).powi(2)).sum::<f64>().sqrt();
            let lf = -coef * if power == 1 { r } else { r * r };
            let t = lf + (0..3).map(|v| unary[v * MS + st[v]] as f64).sum::<f64>();
            for v in 0..3 {
                terms[v * MS + st[v]].push(t);
            }
        }
        let lse = |x: &[f64]| {
            let mx = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            mx + x.iter().map(|t| (t - mx).exp()).sum::<f64>().ln()
        };
        let exact: Vec<f64> = terms.iter().map(|t| lse(t)).collect();
        for v in 0..3 {
            let z = lse(&exact[v * MS..(v + 1) * MS]);
            for k in 0..MS {
                let want = exact[v * MS + k] - z;
                let got = b[v * MS + k] as f64;
                assert!((got - want).abs() <= 1e-4 + 1e-6 * want.abs(), "power {power}, var {v}, state {k}: log belief {got} vs {want}");
            }
        }
    }
}

#[test]
fn one_collision_factor_gives_exact_marginals() {
    let (pos, unary) = random_problem(2, 5);
    let graph = Graph { m: M, num_vars: 2, temporal: vec![], collision: vec![[0, 1]], limb: vec![], limb_bone: vec![], incoming: vec![slots(&[0]), slots(&[1])], frame_vars: vec![] };
    let params = CrfParams { factors: Factors::Collision, schedule: Schedule::Sweep, iterations: 3, damping: 0.0, collision_centre_m: 0.04, ..Default::default() };
    let mut e = engine_with(&graph, &pos, &unary, &params);
    belief_propagation(&mut e, &graph, &params).unwrap();
    let b = e.read_beliefs().unwrap();
    let (k, c) = (params.collision_sharpness_per_m as f64, params.collision_centre_m as f64);
    let marg = marginals(2, |s| {
        let d = dist(pos[s[0]], pos[M + s[1]]);
        (unary[s[0]] as f64 + unary[M + s[1]] as f64).exp() / (1.0 + (k * (c - d)).exp())
    });
    for v in 0..2 {
        for s in 0..M {
            let got = (b[v * M + s] as f64).exp();
            assert!((got - marg[v][s]).abs() < 2e-5, "var {v}, state {s}: {got} vs {}", marg[v][s]);
        }
    }
}

/// Limb factors along a path of four joints (a tree of three bones, one length each): the
/// limb rounds are exact once evidence has crossed it, one bone a round.
#[test]
fn limb_factors_on_a_tree_give_exact_marginals() {
    let pfs = [posefuse::associate::PersonFrame { person: 0, frame: 0, views: Vec::new() }];
    let graph = Graph::build_with(&pfs, 1, M, Factors::Limb, 4, &[], &[(0, 1), (1, 2), (2, 3)]);
    assert_eq!((graph.limb.len(), graph.limb_bone.clone()), (3, vec![0, 1, 2]));
    let (pos, unary) = random_problem(4, 31);
    // The middle bone with a rise term (as a shin's: k = 200 along z, h = 10 cm), the last
    // uncapped (as a bone to a joint no camera saw).
    let k = 200.0f32.sqrt();
    let bones = [
        LimbBone { length: 0.05, coef: 300.0, cap: 4.0, ..Default::default() },
        LimbBone { length: 0.03, coef: 500.0, rise_margin: 0.1 * k, cap: 4.0, rise: [0.0, 0.0, k, 0.0] },
        LimbBone { length: 0.08, coef: 200.0, cap: posefuse::crf::UNSEEN_LIMB_CAP_NATS, ..Default::default() },
    ];
    let params = CrfParams { factors: Factors::Limb, schedule: Schedule::Parallel, iterations: 4, limb_rounds: 1, ..Default::default() };
    let mut e = engine_with(&graph, &pos, &unary, &params);
    e.set_limb_bones(&bones).unwrap();
    belief_propagation(&mut e, &graph, &params).unwrap();
    let b = e.read_beliefs().unwrap();
    let marg = marginals(4, |s| {
        let mut log_p: f64 = (0..4).map(|v| unary[v * M + s[v]] as f64).sum();
        for (k, bone) in bones.iter().enumerate() {
            let (a, b) = (pos[k * M + s[k]], pos[(k + 1) * M + s[k + 1]]);
            let e = dist(a, b) - bone.length as f64;
            let up: f64 = (0..3).map(|i| (a[i] - b[i]) as f64 * bone.rise[i] as f64).sum();
            let rise = (bone.rise_margin as f64 - up).max(0.0);
            log_p -= (bone.coef as f64 * e * e + rise * rise).min(bone.cap as f64);
        }
        log_p.exp()
    });
    for v in 0..4 {
        for k in 0..M {
            let got = (b[v * M + k] as f64).exp();
            assert!((got - marg[v][k]).abs() < 2e-5, "var {v}, state {k}: {got} vs {}", marg[v][k]);
        }
    }
}

/// A temporal chain of 6 frames (4 overlapping ternary factors: a loopy factor graph) is a tree
/// on pairs of frames, so the chain blocks are exact: one block (sweep) after one iteration,
/// blocks of 1 or 2 factors (parallel, separators between them) once the separators have
/// crossed the chain.
#[test]
fn temporal_chain_blocks_give_exact_marginals() {
    const T: usize = 6;
    let pfs: Vec<posefuse::associate::PersonFrame> = (0..T).map(|frame| posefuse::associate::PersonFrame { person: 0, frame, views: Vec::new() }).collect();
    let graph = Graph::build_with(&pfs, T, M, Factors::Temporal, 1, &[], &[]);
    assert_eq!(graph.temporal.len(), T - 2);
    let (mut pos, unary) = random_problem(T, 21);
    for (i, p) in pos.iter_mut().enumerate() {
        p[0] += 0.03 * (i / M) as f32;
    }
    for power in [1, 2] {
        let coef = CrfParams { temporal_power: power, ..Default::default() }.temporal_coef() as f64;
        let marg = marginals(T, |s| {
            let mut log_p: f64 = (0..T).map(|t| unary[t * M + s[t]] as f64).sum();
            for t in 1..T - 1 {
                let (p, mid, n) = (pos[(t - 1) * M + s[t - 1]], pos[t * M + s[t]], pos[(t + 1) * M + s[t + 1]]);
                let r = dist(mid, [(p[0] + n[0]) / 2.0, (p[1] + n[1]) / 2.0, (p[2] + n[2]) / 2.0, 0.0]);
                log_p -= coef * if power == 1 { r } else { r * r };
            }
            log_p.exp()
        });
        for (schedule, block_factors, iterations) in [(Schedule::Sweep, 16, 1), (Schedule::Parallel, 1, 5), (Schedule::Parallel, 2, 3)] {
            let params = CrfParams { factors: Factors::Temporal, schedule, block_factors, iterations, temporal_power: power, ..Default::default() };
            let mut e = engine_with(&graph, &pos, &unary, &params);
            belief_propagation(&mut e, &graph, &params).unwrap();
            let b = e.read_beliefs().unwrap();
            for v in 0..T {
                for k in 0..M {
                    let got = (b[v * M + k] as f64).exp();
                    assert!((got - marg[v][k]).abs() < 2e-5, "power {power}, {schedule:?} blocks of {block_factors}: var {v}, state {k}: {got} vs {}", marg[v][k]);
                }
            }
        }
    }
}
