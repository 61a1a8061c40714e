//! The GPU engine against its CPU twins: each kernel on seeded random inputs (sizes that are not
//! multiples of the workgroup size, outputs starting as NaN), end to end on synthetic scenes for
//! every schedule and factor combination, and through forced small chunks.

mod common;

use common::*;
use posefuse::bp::Engine;
use posefuse::bp::engine::Problem;
use posefuse::bp::types::LimbBone;
use posefuse::bp::schedule;
use posefuse::crf::{CrfParams, Factors, Graph, MAX_FACTORS_PER_VAR, NO_SLOT, Schedule, SlotLayout};
use posefuse::rng::uniform;

/// Largest difference of normalised distributions given as logs, compared as probabilities
/// (a log-domain difference of a state with probability e^-80 says nothing). NaN never passes.
fn max_prob_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| if x.is_nan() || y.is_nan() { f32::INFINITY } else { (x.exp() - y.exp()).abs() }).fold(0.0, f32::max)
}

/// Largest difference of logs relative to their size (1 + |x|): f32's precision is relative.
fn max_log_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| if x.is_nan() || y.is_nan() { f32::INFINITY } else { (x - y).abs() / (1.0 + x.abs()) }).fold(0.0, f32::max)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| if x.is_nan() || y.is_nan() { f32::INFINITY } else { (x - y).abs() }).fold(0.0, f32::max)
}

/// A random graph: `n` variables, temporal triples, collision pairs and limb pairs over them.
fn random_graph(n: usize, m: usize, seed: u64) -> Graph {
    let u = |k: u64, w: u64| (uniform(seed, &[k, w]) * n as f64) as u32;
    let mut incoming = vec![[NO_SLOT; MAX_FACTORS_PER_VAR]; n];
    fn free(incoming: &mut [[u32; MAX_FACTORS_PER_VAR]], v: u32, slot: usize) -> bool {
        match incoming[v as usize].iter_mut().find(|s| **s == NO_SLOT) {
            Some(s) => {
                *s = slot as u32;
                true
            }
            None => false,
        }
    }
    let mut temporal = Vec::new();
    for k in 0..(n as u64 * 2) {
        let t = [u(k, 0), u(k, 1), u(k, 2)];
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || temporal.len() >= 70 {
            continue;
        }
        let f = temporal.len();
        if (0..3).all(|r| incoming[t[r] as usize].iter().filter(|s| **s == NO_SLOT).count() >= 2) {
            for (r, &v) in t.iter().enumerate() {
                assert!(free(&mut incoming, v, SlotLayout::default().temporal(f, r)));
            }
            temporal.push(t);
        }
    }
    // The slots as the graph lays them out, the counts of the factor types before known.
    let slots = |collision: usize| SlotLayout { temporal: temporal.len(), collision, limb: 0 };
    let mut collision = Vec::new();
    for k in 0..n as u64 {
        let p = [u(k, 7), u(k, 8)];
        if p[0] != p[1] && (0..2).all(|r| incoming[p[r] as usize].contains(&NO_SLOT)) && collision.len() < 29 {
            let g = collision.len();
            assert!(free(&mut incoming, p[0], slots(0).collision(g, 0)));
            assert!(free(&mut incoming, p[1], slots(0).collision(g, 1)));
            collision.push(p);
        }
    }
    let (mut limb, mut limb_bone) = (Vec::new(), Vec::new());
    for k in 0..n as u64 {
        let p = [u(k, 11), u(k, 12)];
        if p[0] != p[1] && (0..2).all(|r| incoming[p[r] as usize].contains(&NO_SLOT)) && limb.len() < 37 {
            let l = limb.len();
            assert!(free(&mut incoming, p[0], slots(collision.len()).limb(l, 0)));
            assert!(free(&mut incoming, p[1], slots(collision.len()).limb(l, 1)));
            limb.push(p);
            limb_bone.push(l as u32);
        }
    }
    Graph { m, num_vars: n, temporal, collision, limb, limb_bone, incoming, frame_vars: vec![0, n] }
}

/// Each limb factor's shape: lengths of 0.1 to 0.4 m, sigma 3 to 10 cm; every other factor
/// with a rise term along a random direction (k 100 to 400, h 10 cm, as the shins have), so
/// that both forms are compared.
fn random_bones(graph: &Graph, seed: u64) -> Vec<LimbBone> {
    (0..graph.limb.len())
        .map(|l| {
            let u = |k: u64| uniform(seed, &[l as u64, k]) as f32;
            let sigma = 0.03 + 0.07 * u(21);
            let (rise, rise_margin) = match l % 2 {
                0 => ([0.0; 4], 0.0),
                _ => {
                    let k = 100.0 + 300.0 * u(22);
                    let d = [u(23) - 0.5, u(24) - 0.5, u(25) - 0.5];
                    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
                    let s = k.sqrt() / n;
                    ([d[0] * s, d[1] * s, d[2] * s, 0.0], k.sqrt() * 0.1)
                }
            };
            LimbBone { length: 0.1 + 0.3 * u(20), coef: 1.0 / (2.0 * sigma * sigma), rise_margin, cap: if l % 3 == 2 { f32::MAX } else { 4.0 }, rise }
        })
        .collect()
}

/// A CPU engine and `gpu`, both prepared for `problem` with the data term `unary` and their
/// messages reset.
fn prepare_both(problem: &Problem, unary: &[f32], gpu: &mut posefuse::bp::gpu::GpuEngine) -> posefuse::bp::cpu::CpuEngine {
    let mut cpu = posefuse::bp::cpu::CpuEngine::new();
    for e in [&mut cpu as &mut dyn Engine, gpu] {
        e.prepare(problem).unwrap();
        e.set_unary(unary).unwrap();
        e.reset_messages().unwrap();
    }
    cpu
}

#[test]
fn each_kernel_matches_its_cpu_twin_on_random_inputs() {
    let Some(mut gpu) = gpu_engine() else { return };
    // M = 128, the largest: lavapipe stops an invocation's loops after 65535 iterations in
    // all, which the temporal kernel's sums must stay under.
    for (seed, m, n) in [(1u64, 16usize, 67usize), (2, 24, 45), (3, 128, 21)] {
        let graph = random_graph(n, m, seed);
        assert!(graph.temporal.len() % 64 != 0 && !graph.collision.is_empty() && !graph.limb.is_empty());
        let bones = random_bones(&graph, seed);
        let positions: Vec<[f32; 4]> = (0..n * m).map(|i| std::array::from_fn(|k| if k < 3 { 0.3 * uniform(seed, &[i as u64, k as u64, 5]) as f32 } else { 0.0 })).collect();
        let unary: Vec<f32> = (0..n * m).map(|i| -6.0 * uniform(seed, &[i as u64, 9]) as f32).collect();
        // The last: shared/bench's sharp factor (-1250 per metre), which spans hundreds of nats
        // here, and a data term spanning 150, so that many of the temporal kernel's scaled sums
        // are untrusted and redone.
        for (power, damping, sigma, spread) in [(2u32, 0.0f32, 0.05f32, 1.0f32), (1, 0.5, 0.05, 1.0), (1, 0.0, 0.02, 25.0)] {
            let unary: Vec<f32> = unary.iter().map(|u| u * spread).collect();
            let params = CrfParams { temporal_power: power, damping, temporal_sigma_m: sigma, ..Default::default() };
            let problem = Problem { graph: &graph, positions: &positions, cameras: &[], maps: &[], pf_frames: &[], joint_cams: &[], params: &params };
            let mut cpu = prepare_both(&problem, &unary, &mut gpu);
            cpu.set_limb_bones(&bones).unwrap();
            gpu.set_limb_bones(&bones).unwrap();
            // The sharp factor's terms are hundreds of nats before normalisation, where one f32
            // ulp is 3e-5: its messages agree to that.
            let tol = if spread > 1.0 { 5e-5 } else { 1e-5 };
            let compare = |what: &str, a: &mut dyn Engine, b: &mut dyn Engine| {
                let d = max_prob_diff(&a.read_beliefs().unwrap(), &b.read_beliefs().unwrap());
                let dm = max_prob_diff(&a.read_messages().unwrap(), &b.read_messages().unwrap());
                assert!(d <= tol && dm <= tol, "{what} (seed {seed}, M {m}, power {power}, sigma {sigma}): beliefs differ by {d}, messages by {dm}");
            };
            let (c, g): (&mut dyn Engine, &mut dyn Engine) = (&mut cpu, &mut gpu);
            c.beliefs(0..n).unwrap();
            g.beliefs(0..n).unwrap();
            compare("belief", c, g);
            for it in 0..2 {
                c.temporal(0..graph.temporal.len()).unwrap();
                g.temporal(0..graph.temporal.len()).unwrap();
                compare(&format!("temporal, iteration {it}"), c, g);
                // In the log domain too, down to the least likely state: the sharp factor's
                // untrusted inner sums are redone the same way on both engines.
                let dl = max_log_diff(&c.read_messages().unwrap(), &g.read_messages().unwrap());
                assert!(dl <= 1e-3, "temporal, iteration {it} (seed {seed}, M {m}, power {power}, sigma {sigma}): log messages differ by {dl}");
                c.collision(0..graph.collision.len()).unwrap();
                g.collision(0..graph.collision.len()).unwrap();
                compare(&format!("collision, iteration {it}"), c, g);
                // Limb factors from the second on: a range that starts inside the buffer.
                c.limb(1..graph.limb.len()).unwrap();
                g.limb(1..graph.limb.len()).unwrap();
                compare(&format!("limb, iteration {it}"), c, g);
                // Beliefs of a range that does not start at 0 or end on a workgroup boundary.
                c.beliefs(3..n).unwrap();
                g.beliefs(3..n).unwrap();
                compare(&format!("belief, iteration {it}"), c, g);
            }
            let (ca, cc) = c.argmax().unwrap();
            let (ga, gc) = g.argmax().unwrap();
            assert_eq!(ca, ga, "argmax");
            let de = max_diff(cc.as_flattened(), gc.as_flattened());
            assert!(de <= tol, "estimate (seed {seed}, M {m}, power {power}, sigma {sigma}) differs by {de}");
        }
    }
}

/// The chain kernel on temporal chains cut into blocks (separators both ways, a one-factor
/// block at a chain's end, a chain broken by a missing frame), both sides of the body in turn,
/// with the collision kernel between, for two iterations (both separator halves). Then at the
/// largest M in the default 16-factor blocks, whose steps take more loop iterations than
/// lavapipe allows one dispatch.
#[test]
fn chain_kernel_matches_its_cpu_twin_across_block_borders() {
    let Some(mut gpu) = gpu_engine() else { return };
    // Two people over 23 frames (chains of 21, 8 and 10 factors) at M = 16; at M = 128 one
    // person over 21 frames, a 16-factor block and a 3-factor one.
    for (m, block_factors, frames, people, cases) in [(16usize, 4usize, 23usize, 2usize, &[(2u32, 0.0f32), (1, 0.5)][..]), (128, 16, 21, 1, &[(2, 0.0)][..])] {
        chain_kernel_case(&mut gpu, m, block_factors, frames, people, cases);
    }
}

fn chain_kernel_case(gpu: &mut posefuse::bp::gpu::GpuEngine, m: usize, block_factors: usize, frames: usize, people: usize, cases: &[(u32, f32)]) {
    let joints = 3usize;
    let pfs: Vec<posefuse::associate::PersonFrame> = (0..frames)
        .flat_map(|t| (0..people).map(move |person| (t, person)))
        .filter(|&(t, person)| !(person == 1 && t == 10))
        .map(|(frame, person)| posefuse::associate::PersonFrame { person, frame, views: Vec::new() })
        .collect();
    // A bone between joints 0 and 1: the blocks' evidence includes its messages.
    let graph = Graph::build_with(&pfs, frames, m, Factors::All, joints, &[(1, 2)], &[(0, 1)]);
    let n = graph.num_vars;
    let seed = 7u64;
    // Hypotheses scattered around a walk, so that the temporal factor matters.
    let positions: Vec<[f32; 4]> = (0..n * m)
        .map(|i| {
            let t = (i / m / joints) as f32 / 2.0;
            std::array::from_fn(|k| if k < 3 { 0.02 * t * (k as f32 + 1.0) + 0.08 * uniform(seed, &[i as u64, k as u64]) as f32 } else { 0.0 })
        })
        .collect();
    let unary: Vec<f32> = (0..n * m).map(|i| -6.0 * uniform(seed, &[i as u64, 9]) as f32).collect();
    for &(power, damping) in cases {
        let params = CrfParams { temporal_power: power, damping, block_factors, ..Default::default() };
        let blocks = graph.temporal_blocks(params.block_factors());
        assert!(blocks.left_start > 0 && blocks.left_start < blocks.blocks.len());
        if block_factors == 4 {
            assert!(blocks.blocks.iter().any(|b| b[1] == 3 && b[2] != posefuse::crf::NO_BLOCK), "a one-factor block after another");
        } else {
            assert!(blocks.max_vars == block_factors + 2 && posefuse::bp::gpu::chain_steps_per_dispatch(m, blocks.max_vars) < 2 * blocks.max_vars - 1);
        }
        let problem = Problem { graph: &graph, positions: &positions, cameras: &[], maps: &[], pf_frames: &[], joint_cams: &[], params: &params };
        let mut cpu = prepare_both(&problem, &unary, gpu);
        let bones = vec![LimbBone { length: 0.05, coef: 200.0, cap: 4.0, ..Default::default() }; graph.limb.len()];
        cpu.set_limb_bones(&bones).unwrap();
        gpu.set_limb_bones(&bones).unwrap();
        cpu.beliefs(0..n).unwrap();
        gpu.beliefs(0..n).unwrap();
        let (c, g): (&mut dyn Engine, &mut dyn Engine) = (&mut cpu, gpu);
        for parity in [0u32, 1] {
            for side in [posefuse::crf::Side::Right, posefuse::crf::Side::Left] {
                for e in [&mut *c, &mut *g] {
                    e.chain(side, parity).unwrap();
                    e.beliefs(0..n).unwrap();
                    e.collision(0..graph.collision.len()).unwrap();
                    e.beliefs(0..n).unwrap();
                    e.limb(0..graph.limb.len()).unwrap();
                    e.beliefs(0..n).unwrap();
                }
                let (bc, bg) = (c.read_beliefs().unwrap(), g.read_beliefs().unwrap());
                let (mc, mg) = (c.read_messages().unwrap(), g.read_messages().unwrap());
                assert!(bc.iter().all(|x| x.is_finite()));
                let (d, dm) = (max_prob_diff(&bc, &bg), max_prob_diff(&mc, &mg));
                assert!(d <= 1e-5 && dm <= 1e-5, "chain (M {m}, power {power}, parity {parity}): beliefs differ by {d}, messages by {dm}");
            }
        }
    }
}

#[test]
fn data_term_matches_its_cpu_twin() {
    let Some(mut gpu) = gpu_engine() else { return };
    let scene = small_scene(5, 21);
    let mut cfg = config(Factors::All, 24);
    cfg.hypotheses.seed = 4;
    let pfs = posefuse::associate::associate(&scene, &cfg.association);
    let positions = posefuse::hypotheses::generate(&scene, &pfs, &cfg.hypotheses).unwrap();
    let graph = Graph::build(&pfs, scene.frames, 24, Factors::All);
    assert!(graph.num_vars * 24 % 64 != 0 || graph.num_vars % 64 != 0);
    let cams: Vec<_> = scene.cameras.iter().map(|c| c.gpu()).collect();
    let inputs = posefuse::pipeline::engine_inputs(&scene, &pfs, &posefuse::evidence::joint_views(&scene, &pfs)).unwrap();
    let problem = Problem { graph: &graph, positions: &positions, cameras: &cams, maps: &inputs.maps, pf_frames: &inputs.pf_frames, joint_cams: &inputs.joint_cams, params: &cfg.crf };
    let mut cpu = posefuse::bp::cpu::CpuEngine::new();
    cpu.prepare(&problem).unwrap();
    gpu.prepare(&problem).unwrap();
    schedule::data_term(&mut cpu, &graph, &schedule::chunks(scene.frames, 2), |f0, n| scene.heat_chunk(f0, n)).unwrap();
    schedule::data_term(&mut gpu, &graph, &schedule::chunks(scene.frames, 2), |f0, n| scene.heat_chunk(f0, n)).unwrap();
    let (a, b) = (cpu.read_unary().unwrap(), gpu.read_unary().unwrap());
    assert!(a.iter().all(|x| x.is_finite()));
    let d = max_diff(&a, &b);
    assert!(d <= 1e-5, "data term differs by {d}");
}

/// The CPU/GPU contract (`posefuse::modes::verify`) end to end, for every schedule and factor
/// combination (each on its own scene seed): data term and beliefs within their bounds, the
/// same chosen hypothesis wherever the best two beliefs are not a near tie, estimates within
/// their bound where the choices agree.
#[test]
fn gpu_and_cpu_keep_the_contract_end_to_end() {
    use posefuse::modes::verify::{Tolerances, verify};
    let Some(mut gpu) = gpu_engine() else { return };
    let tol = Tolerances::default();
    let (mut seed, mut worst) = (0, 0.0f32);
    for schedule in [Schedule::Parallel, Schedule::Sweep, Schedule::Flooding] {
        for factors in [Factors::Data, Factors::Temporal, Factors::Collision, Factors::Limb, Factors::All] {
            seed += 1;
            let scene = small_scene(8, seed);
            let mut cfg = config(factors, 16);
            cfg.crf.schedule = schedule;
            let a = verify(&scene, &cfg, &mut posefuse::bp::cpu::CpuEngine::new(), &mut gpu, &tol).unwrap();
            assert!(a.variables > 200, "{a:?}");
            assert!(a.failures(&tol).is_empty(), "seed {seed}, {schedule:?}, {factors:?}: {:?}", a.failures(&tol));
            worst = worst.max(a.belief);
        }
    }
    eprintln!("largest belief difference over every schedule and factor combination: {worst:.2e}");
}

/// The people whose limb comes out stretched are solved again on the GPU engine as on the CPU
/// one (`tests/datasets.rs` has the case: a wrist two views agree on wrongly, Panoptic 1698):
/// the same limbs back in range, and the same chosen hypotheses as the CPU engine's wherever
/// the window's first solve chose alike.
#[test]
fn people_with_a_stretched_limb_are_solved_again_on_the_gpu() {
    let Some(scene) = common::panoptic_clip(1680, 1715) else { return };
    let Some(mut gpu) = gpu_engine() else { return };
    let cfg = posefuse::Config::for_frame_rate(29.97);
    let on_gpu = posefuse::reconstruct(&scene, &cfg, &mut gpu).unwrap();
    let on_cpu = posefuse::reconstruct(&scene, &cfg, &mut posefuse::bp::cpu::CpuEngine::new()).unwrap();
    let same = on_gpu.chosen.iter().zip(&on_cpu.chosen).filter(|(a, b)| a == b).count();
    eprintln!("{same} of {} chosen hypotheses the same", on_cpu.chosen.len());
    assert!(same * 100 >= on_cpu.chosen.len() * 99, "{same} of {} chosen hypotheses the same", on_cpu.chosen.len());
    common::assert_limbs_in_range_after(&on_gpu.poses, 1680);
}

#[test]
fn small_chunks_give_the_same_result_as_one_chunk() {
    let Some(gpu) = gpu_engine() else { return };
    let scene = small_scene(9, 11);
    // 3 workgroups per dispatch, two frames of heat maps per upload, 3-frame data-term chunks.
    let frame_bytes = (scene.frame_stride() * 4) as u64;
    let mut small = gpu.with_limits(3, 2 * frame_bytes);
    for schedule in [Schedule::Parallel, Schedule::Flooding] {
        let mut cfg = config(Factors::All, 16);
        cfg.crf.schedule = schedule;
        let whole = posefuse::reconstruct(&scene, &cfg, &mut gpu_engine().unwrap()).unwrap();
        cfg.chunk_frames = 3;
        let chunked = posefuse::reconstruct(&scene, &cfg, &mut small).unwrap();
        assert_eq!(whole.chosen, chunked.chosen, "{schedule:?}");
        assert_eq!(whole.poses, chunked.poses, "{schedule:?}");
    }
}

/// A read-back that the device rejects (here: a buffer that cannot be copied from) is an
/// error naming what failed, not a buffer of zeros.
#[test]
fn a_rejected_readback_is_an_error() {
    if gpu_engine().is_none() {
        return;
    }
    let gpu = posefuse::bp::gpu::device::Gpu::open().unwrap();
    let usage = wgpu::BufferUsages::STORAGE;
    let buffer = gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some("not a copy source"), size: 64, usage, mapped_at_creation: false });
    let err = gpu.read(&buffer, 64).expect_err("reading a buffer without COPY_SRC");
    assert!(err.to_string().contains("reading back a GPU buffer"), "{err}");
}
