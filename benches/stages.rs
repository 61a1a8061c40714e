//! `cargo bench`: per-stage CPU and GPU engine times (the GPU on a hardware adapter) on the
//! built-in synthetic scene, and BP on the shared/bench instances (when ../shared/bench is
//! there). The same code as `posefuse bench`, so that the two agree; see BENCHMARKS.md for
//! recorded figures.

use posefuse::bp::Engine;
use std::time::Instant;

fn time_reconstruct(scene: &posefuse::Scene, cfg: &posefuse::Config, engine: &mut dyn Engine) -> Vec<(&'static str, f64)> {
    posefuse::reconstruct(scene, cfg, engine).expect("warm-up");
    let runs: Vec<_> = (0..3).map(|_| posefuse::reconstruct(scene, cfg, engine).expect("run")).collect();
    let n = runs[0].timings.len();
    (0..n)
        .map(|i| {
            let mut v: Vec<f64> = runs.iter().map(|r| r.timings[i].1).collect();
            v.sort_by(f64::total_cmp);
            (runs[0].timings[i].0, v[1])
        })
        .collect()
}

fn main() {
    // `cargo bench -- --quick` (or any filter argument) keeps to the scene benchmark.
    let quick = std::env::args().any(|a| a == "--quick");
    let scene = posefuse::input::synth::generate(&posefuse::input::synth::SynthConfig::default());
    let cfg = posefuse::Config::default();
    println!("machine: {}", posefuse::modes::bench::machine());
    let t = Instant::now();
    let cpu = time_reconstruct(&scene, &cfg, &mut posefuse::bp::cpu::CpuEngine::new());
    println!("cpu  {:?}   ({:.1} s wall for 4 runs)", cpu, t.elapsed().as_secs_f64());
    match posefuse::bp::gpu::GpuEngine::new() {
        // As `posefuse bench`: a software adapter (lavapipe) takes minutes on this scene.
        Ok(g) if g.is_software() => println!("gpu  not timed: the only adapter is a software one ({}); `posefuse bench --backend gpu` times it", g.adapter_name()),
        Ok(mut g) => {
            let name = g.backend();
            let gpu = time_reconstruct(&scene, &cfg, &mut g);
            println!("gpu  {:?}   ({name})", gpu);
            let bp = |s: &[(&str, f64)]| s.iter().find(|x| x.0 == "bp").unwrap().1;
            println!("CPU/GPU BP time ratio {:.2}", bp(&cpu) / bp(&gpu));
        }
        Err(e) => println!("gpu  not timed: {e}"),
    }
    if quick {
        return;
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/bench");
    for t in [10, 30, 100, 300] {
        let p = dir.join(format!("instance_T{t}.npz"));
        let Ok(inst) = posefuse::input::bench_instance::read(&p) else {
            println!("instance T={t}: not found at {}", p.display());
            continue;
        };
        let run = posefuse::modes::bench::run_instance(&inst, posefuse::crf::Schedule::Flooding, &mut posefuse::bp::cpu::CpuEngine::new(), 3, None).expect("instance");
        println!("instance T={t}: cpu bp_s {:.3} (median of 3), {:.2e} evaluations/s, mean error {:.4} m", run.bp_s, run.evaluations / run.bp_s, run.mean_error_m);
    }
}
