//! Throughput measurements: per-stage seconds of the CPU and GPU engines on one scene, the
//! operation count, the machine's measured arithmetic floor, and BP on `shared/bench`'s
//! instances against their reference beliefs.
//!
//! Operation count. The work is dominated by the temporal factors, M^3 evaluations of (log
//! factor + two terms, exp, accumulate) per factor and pass. The sweep and parallel schedules
//! solve the temporal chains in blocks (`bp/cpu/chain.rs`): a forward and a backward pass, 2
//! M^3 per factor and iteration; collision factors (2 messages of M^2) run twice an iteration,
//! once after each side of the body (once without temporal factors), and so do the limb
//! factors' rounds. The flooding schedule computes each temporal factor's 3 messages from two
//! shared inner sums (`bp/cpu/temporal.rs`): 2 M^3 evaluations too, but with one log factor and
//! one exp per pair of them (plus the inner sums redone as log-sum-exps, 13-15% of them on
//! `shared/bench`); it runs collision and limb once. So, per BP run,
//!   evaluations = iterations * (2 * M^3 * temporal factors
//!                 + 2 * M^2 * (collision runs * collision factors + limb runs * limb factors))
//! (the chains' marginals and separators, and the flooding messages' sums over the inner sums,
//! add M^2 per variable: under 1/M of the total).

use crate::associate::PersonFrame;
use crate::bp::Engine;
use crate::bp::engine::Problem;
use crate::bp::schedule;
use crate::crf::{CrfParams, Factors, Graph, Schedule};
use crate::error::Result;
use crate::fastmath::exp;
use crate::input::bench_instance::Instance;
use serde::Serialize;
use std::time::Instant;

/// Arithmetic operations (add, sub, mul, compare/select, sqrt) in one evaluation as the kernels
/// write it: residual 9, squared norm 5, log factor 1, two adds, shift 1, exp 19, accumulate 1
/// (38); the flooding schedule's evaluations share by two a residual, squared norm, row minimum,
/// root, exponent (a fused multiply-add) and base-2 exp, and each adds one fused multiply-add
/// ((9 + 5 + 1 + 1 + 2 + 18) / 2 + 2 = 20). Its redone sums are not counted.
pub fn ops_per_evaluation(schedule: Schedule) -> f64 {
    if schedule == Schedule::Flooding { 20.0 } else { 38.0 }
}

pub fn evaluations(graph: &Graph, params: &CrfParams) -> f64 {
    let m = graph.m as f64;
    let collision_runs = if params.schedule == Schedule::Flooding || graph.temporal.is_empty() { 1.0 } else { 2.0 };
    let limb_runs = if params.schedule == Schedule::Flooding { 1.0 } else { collision_runs * params.limb_rounds as f64 };
    let pairwise = 2.0 * m * m * (collision_runs * graph.collision.len() as f64 + limb_runs * graph.limb.len() as f64);
    params.iterations as f64 * (2.0 * m * m * m * graph.temporal.len() as f64 + pairwise)
}

/// The machine: CPU model and cores.
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{model}, {cores} cores")
}

/// Measured peak of independent f32 multiply-adds on this machine, all threads, data in
/// registers (ops/s, a multiply and an add counted as 2, fused or not): the floor of a kernel
/// made of multiply-adds alone. The kernels' other operations (compares, selects, integer and
/// bit operations, square roots) also issue on other execution ports, so a kernel can take
/// less than the floor's time (the chains do: BENCHMARKS.md).
pub fn measure_floor() -> f64 {
    fn kernel<const FUSED: bool>(iters: usize, seed: f32) -> f32 {
        // 8 independent chains of 8 lanes: enough parallelism to hide latency.
        let mut acc = [[seed; 8]; 8];
        let (a, b) = (std::hint::black_box(0.999_999f32), std::hint::black_box(1e-7f32));
        for _ in 0..iters {
            for row in acc.iter_mut() {
                for v in row.iter_mut() {
                    *v = if FUSED { v.mul_add(a, b) } else { *v * a + b };
                }
            }
        }
        acc.iter().flatten().sum()
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn kernel_avx2(iters: usize, seed: f32) -> f32 {
        kernel::<false>(iters, seed)
    }
    // The temporal and chain kernels fuse their multiply-adds where the CPU can: so does the
    // floor (2 ops per fused one; the faster of the two forms counts).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn kernel_fma(iters: usize, seed: f32) -> f32 {
        kernel::<true>(iters, seed)
    }
    let run = |iters: usize, fused: bool| -> f32 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 (and FMA, where used) are present (checked here).
            if fused && std::arch::is_x86_feature_detected!("fma") {
                return unsafe { kernel_fma(iters, 1.0) };
            }
            return unsafe { kernel_avx2(iters, 1.0) };
        }
        // Elsewhere (aarch64) mul_add is one instruction too.
        if fused { kernel::<true>(iters, 1.0) } else { kernel::<false>(iters, 1.0) }
    };
    let iters = 2_000_000;
    let threads = rayon::current_num_threads();
    use rayon::prelude::*;
    let mut best = 0.0f64;
    for fused in [false, true, false, true] {
        let t = Instant::now();
        let s: f32 = (0..threads).into_par_iter().map(|_| run(iters, fused)).sum();
        std::hint::black_box(s);
        best = best.max((threads * iters * 64 * 2) as f64 / t.elapsed().as_secs_f64());
    }
    best
}

#[derive(Clone, Debug, Serialize)]
pub struct InstanceRun {
    pub frames: usize,
    /// Median seconds of one BP run (after a warm-up run).
    pub bp_s: f64,
    pub runs_s: Vec<f64>,
    pub mean_error_m: f64,
    pub evaluations: f64,
    pub max_abs_belief_diff: Option<f64>,
    pub argmax_agreement: Option<f64>,
    #[serde(skip)]
    pub beliefs: Vec<f32>,
}

/// The factor graph of `shared/bench/README.md`: plain-norm temporal factor (-1250 per metre),
/// collision -softplus(15 - 100 d), no damping, 5 iterations, run with `schedule` (flooding is
/// the README's, which its reference beliefs are of; the chains solve the same graph's blocks
/// exactly and converge elsewhere).
fn instance_params(schedule: Schedule) -> CrfParams {
    CrfParams {
        factors: Factors::All,
        schedule,
        iterations: 5,
        temporal_sigma_m: 0.02,
        temporal_power: 1,
        collision_centre_m: 0.15,
        collision_sharpness_per_m: 100.0,
        data_floor: 1e-3,
        damping: 0.0,
        ..CrfParams::default()
    }
}

fn instance_graph(inst: &Instance) -> Graph {
    let pfs: Vec<PersonFrame> = (0..inst.frames).map(|t| PersonFrame { person: 0, frame: t, views: Vec::new() }).collect();
    Graph::build_with(&pfs, inst.frames, inst.m, Factors::All, inst.joints, &inst.pairs, &[])
}

/// BP on an instance with `schedule`: `repeats` timed runs after one warm-up; compared with
/// `reference` (normalised beliefs) when given.
pub fn run_instance(inst: &Instance, schedule: Schedule, engine: &mut dyn Engine, repeats: usize, reference: Option<&[f32]>) -> Result<InstanceRun> {
    let params = instance_params(schedule);
    let graph = instance_graph(inst);
    engine.prepare(&Problem { graph: &graph, positions: &inst.positions, cameras: &[], maps: &[], pf_frames: &[], joint_cams: &[], params: &params })?;
    let mut runs = Vec::new();
    for i in 0..repeats + 1 {
        engine.set_unary(&inst.unary)?;
        engine.finish()?;
        let t = Instant::now();
        schedule::belief_propagation(engine, &graph, &params)?;
        engine.finish()?;
        if i > 0 {
            runs.push(t.elapsed().as_secs_f64());
        }
    }
    let beliefs = engine.read_beliefs()?;
    let (chosen, _) = engine.argmax()?;
    let m = inst.m;
    let err: f64 = chosen
        .iter()
        .enumerate()
        .map(|(v, &k)| {
            let p = inst.positions[v * m + k as usize];
            let g = inst.gt[v];
            (0..3).map(|i| ((p[i] - g[i]) as f64).powi(2)).sum::<f64>().sqrt()
        })
        .sum::<f64>()
        / chosen.len() as f64;
    let (mut diff, mut agree) = (None, None);
    if let Some(r) = reference {
        diff = Some(beliefs.iter().zip(r).map(|(b, r)| (exp(*b) as f64 - *r as f64).abs()).fold(0.0, f64::max));
        let same = (0..chosen.len())
            .filter(|&v| {
                let row = &r[v * m..(v + 1) * m];
                let best = (0..m).fold(0, |b, k| if row[k] > row[b] { k } else { b });
                best == chosen[v] as usize
            })
            .count();
        agree = Some(same as f64 / chosen.len() as f64);
    }
    let mut sorted = runs.clone();
    sorted.sort_by(f64::total_cmp);
    Ok(InstanceRun {
        frames: inst.frames,
        bp_s: sorted[sorted.len() / 2],
        runs_s: runs,
        mean_error_m: err,
        evaluations: evaluations(&graph, &params),
        max_abs_belief_diff: diff,
        argmax_agreement: agree,
        beliefs,
    })
}
