//! `posefuse bench`: per-stage timings of both engines on one scene, or BP on a shared/bench
//! instance; the measurements themselves are in the library (`posefuse::modes::bench`).

use super::{InputArgs, MethodArgs};
use anyhow::Result;
use clap::Args;
use posefuse::bp::{Backend, open_engine};
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    /// A shared/bench instance (.npz): time BP alone on it, with that folder's factor graph.
    #[arg(long)]
    instance: Option<PathBuf>,
    /// Reference beliefs (.npz with `marg`) to compare the instance's beliefs with.
    #[arg(long, requires = "instance")]
    reference: Option<PathBuf>,
    /// The schedule BP runs on the instance: flooding (shared/bench's, the one its reference
    /// beliefs are of), or parallel / sweep to time the chains on the same graph.
    #[arg(long, value_enum, default_value_t = posefuse::crf::Schedule::Flooding, requires = "instance")]
    instance_schedule: posefuse::crf::Schedule,
    /// Timed runs (after one warm-up); the median is reported.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Engines to time: auto (CPU, and the GPU engine on a hardware adapter), cpu or gpu (any
    /// adapter, lavapipe too).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    #[arg(long)]
    json: bool,
    /// The scene to time (default: the built-in synthetic scene).
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    method: MethodArgs,
}


/// Median of per-stage timings over several reconstructions.
fn median_stages(runs: &[posefuse::Reconstruction]) -> Vec<(&'static str, f64)> {
    let stages: Vec<&'static str> = runs[0].timings.iter().map(|t| t.0).collect();
    stages
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let mut v: Vec<f64> = runs.iter().map(|r| r.timings[i].1).collect();
            v.sort_by(f64::total_cmp);
            (*name, v[v.len() / 2])
        })
        .collect()
}

/// The GPU engine to time, or why there is none: with `auto`, as `reconstruct` would use it,
/// on a hardware adapter only (a software one, lavapipe, takes minutes where the CPU engine
/// takes seconds).
fn gpu_to_time(backend: Backend) -> Result<posefuse::bp::gpu::GpuEngine, String> {
    let g = posefuse::bp::gpu::GpuEngine::new().map_err(|e| e.to_string())?;
    if g.is_software() && backend == Backend::Auto {
        return Err(format!("the only GPU adapter is a software one ({}); --backend gpu times it", g.adapter_name()));
    }
    Ok(g)
}

pub fn run(a: BenchArgs) -> Result<()> {
    let machine = posefuse::modes::bench::machine();
    if let Some(path) = &a.instance {
        return instance(&a, path, &machine);
    }
    // Reading the input is part of end to end (heat-map images are decoded inside the stages).
    let started = std::time::Instant::now();
    let scene = a.input.open()?;
    let read_s = started.elapsed().as_secs_f64();
    let cfg = a.method.config(scene.fps);
    let mut report = serde_json::Map::new();
    let mut rows = Vec::new();
    // The CPU engine's BP seconds, for the floor's ratio (a GPU run alone has none).
    let mut cpu_bp = None;
    let mut evals = 0.0;
    for which in [Backend::Cpu, Backend::Gpu] {
        if a.backend != Backend::Auto && a.backend != which {
            continue;
        }
        let mut e: Box<dyn posefuse::bp::Engine> = match which {
            Backend::Gpu => match gpu_to_time(a.backend) {
                Ok(g) => Box::new(g),
                Err(reason) if a.backend == Backend::Gpu => return Err(anyhow::anyhow!(reason)),
                Err(reason) => {
                    eprintln!("posefuse bench: no GPU timing: {reason}");
                    report.insert("gpu".into(), serde_json::json!({"bp_s": null, "reason": reason}));
                    continue;
                }
            },
            _ => Box::new(posefuse::bp::cpu::CpuEngine::new()),
        };
        let (row, json, e_evals) = time_engine(&scene, &cfg, e.as_mut(), a.repeat.max(1))?;
        evals = e_evals;
        if which == Backend::Cpu {
            cpu_bp = Some(row.3);
        }
        report.insert(if which == Backend::Cpu { "cpu" } else { "gpu" }.into(), json);
        rows.push(row);
    }
    let floor = posefuse::modes::bench::measure_floor();
    let ops = evals * posefuse::modes::bench::ops_per_evaluation(cfg.crf.schedule);
    report.insert("frames".into(), scene.frames.into());
    report.insert("evaluations".into(), evals.into());
    report.insert("ops".into(), ops.into());
    report.insert("floor_ops_per_s".into(), floor.into());
    report.insert("machine".into(), machine.clone().into());
    report.insert("read_s".into(), read_s.into());
    // From videos, reading is the 2D stage: decoding and the network on every camera-frame.
    let camera_frames = scene.frames * scene.cameras.len();
    let network = a.input.videos.is_some().then(|| camera_frames as f64 / read_s);
    report.insert("network_camera_frames_per_s".into(), network.into());
    if let Some(first) = rows.first() {
        report.insert("frames_per_s".into(), (scene.frames as f64 / first.2).into());
        report.insert("end_to_end_frames_per_s".into(), (scene.frames as f64 / (read_s + first.2)).into());
    }
    if let Some(bp) = cpu_bp {
        report.insert("cpu_bp_over_floor".into(), (bp / (ops / floor)).into());
    }
    report.entry("gpu").or_insert(serde_json::json!({"bp_s": null}));
    if a.json {
        println!("{}", serde_json::Value::Object(report));
        return Ok(());
    }
    let stage_2d = network.map_or(String::new(), |r| format!(" (the 2D network and decoding: {camera_frames} camera-frames, {r:.1}/s)"));
    println!("posefuse bench: {} ({} frames), {machine}; reading {read_s:.3} s{stage_2d}", scene.name, scene.frames);
    for (name, stages, total, bp, kernels) in &rows {
        let s: Vec<String> = stages.iter().map(|(n, t)| format!("{n} {t:.3}")).collect();
        println!("  {name}: {}   total {total:.3} s   {:.1} frames/s ({:.1} with reading)   BP {:.2e} evaluations/s", s.join("   "), scene.frames as f64 / total, scene.frames as f64 / (read_s + total), evals / bp);
        let k: Vec<String> = kernels.iter().map(|(n, t, calls)| format!("{n} {t:.3} ({calls}x)")).collect();
        println!("    per kernel, one run, each call waited for: {}", k.join("   "));
    }
    if rows.len() == 2 {
        println!("  CPU/GPU time ratio: BP {:.2}, total {:.2}", rows[0].3 / rows[1].3, rows[0].2 / rows[1].2);
    }
    println!("  BP work: {evals:.3e} evaluations x {} ops = {ops:.3e} ops; measured floor {floor:.3e} ops/s", posefuse::modes::bench::ops_per_evaluation(cfg.crf.schedule));
    if let Some(bp) = cpu_bp {
        println!("  CPU BP takes {:.2}x the floor's time ({:.3} s vs {:.3} s)", bp / (ops / floor), bp, ops / floor);
    }
    Ok(())
}

/// BP on a shared/bench instance, timed and compared with its reference beliefs.
fn instance(a: &BenchArgs, path: &std::path::Path, machine: &str) -> Result<()> {
    let inst = posefuse::input::bench_instance::read(path)?;
    let reference = a.reference.as_ref().map(|r| posefuse::input::bench_instance::read_reference(r, &inst)).transpose()?;
    let mut engine = match a.backend {
        Backend::Gpu => open_engine(Backend::Gpu)?,
        _ => open_engine(Backend::Cpu)?,
    };
    let run = posefuse::modes::bench::run_instance(&inst, a.instance_schedule, engine.as_mut(), a.repeat.max(1), reference.as_deref())?;
    // Named as the options record it (serde's lowercase names).
    let schedule = serde_json::to_value(a.instance_schedule)?.as_str().unwrap_or_default().to_string();
    if a.json {
        let mut v = serde_json::to_value(&run)?;
        v["machine"] = machine.into();
        v["schedule"] = schedule.into();
        v["backend"] = engine.backend().into();
        println!("{v}");
    } else {
        println!("posefuse bench --instance {} ({} frames, {schedule} schedule, {})", path.display(), inst.frames, engine.backend());
        println!("  bp_s {:.3} (median of {}: {:?})   evaluations {:.3e}   {:.2e} evaluations/s", run.bp_s, run.runs_s.len(), run.runs_s.iter().map(|s| (s * 1000.0).round() / 1000.0).collect::<Vec<_>>(), run.evaluations, run.evaluations / run.bp_s);
        println!("  mean_error_m {:.4}", run.mean_error_m);
        if let (Some(d), Some(g)) = (run.max_abs_belief_diff, run.argmax_agreement) {
            println!("  max_abs_belief_diff {d:.2e}   argmax_agreement {:.4}", g);
            if a.instance_schedule != posefuse::crf::Schedule::Flooding {
                println!("  (the reference is flooding's fixed point: the chains' beliefs are not meant to match it)");
            }
        }
        println!("  machine: {machine}");
    }
    Ok(())
}

/// One engine's timing row: (backend, median stage seconds, total, BP, per-kernel seconds and calls).
type Row = (String, Vec<(&'static str, f64)>, f64, f64, Vec<(&'static str, f64, usize)>);

/// `repeat` timed runs of one engine after a warm-up, and one more with each engine call timed:
/// its row, its JSON, and the BP evaluations of a run.
fn time_engine(scene: &posefuse::Scene, cfg: &posefuse::Config, e: &mut dyn posefuse::bp::Engine, repeat: usize) -> Result<(Row, serde_json::Value, f64)> {
    posefuse::reconstruct(scene, cfg, e)?; // warm-up: pipeline compilation, caches
    let runs: Vec<_> = (0..repeat).map(|_| posefuse::reconstruct(scene, cfg, e)).collect::<Result<_, _>>()?;
    let stages = median_stages(&runs);
    // One more run, each engine call timed on its own (data term and BP kernels).
    let mut timer = posefuse::bp::stage_timer::StageTimer::new(e);
    posefuse::reconstruct(scene, cfg, &mut timer)?;
    let kernels: Vec<(&'static str, f64, usize)> = timer.stages.into_iter().filter(|s| !matches!(s.0, "prepare" | "reset")).collect();
    let pfs = posefuse::associate::associate(scene, &cfg.association);
    let graph = posefuse::crf::Graph::build(&pfs, scene.frames, cfg.hypotheses.m, cfg.crf.factors);
    let evals = posefuse::modes::bench::evaluations(&graph, &cfg.crf);
    let total: f64 = stages.iter().map(|s| s.1).sum();
    let bp = stages.iter().find(|s| s.0 == "bp").map_or(0.0, |s| s.1);
    let st: serde_json::Map<String, serde_json::Value> = stages.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
    let ks: serde_json::Map<String, serde_json::Value> = kernels.iter().map(|(n, s, calls)| (n.to_string(), serde_json::json!({"s": s, "calls": calls}))).collect();
    let json = serde_json::json!({"backend": e.backend(), "bp_s": bp, "total_s": total, "stages_s": st, "kernels": ks, "frames_per_s": scene.frames as f64 / total, "evaluations_per_s": evals / bp});
    Ok(((e.backend(), stages, total, bp, kernels), json, evals))
}
