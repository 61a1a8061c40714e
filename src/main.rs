//! The posefuse command line: reconstruct | synth | eval | bench | info.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use posefuse::crf::{Factors, Schedule};
use posefuse::eval::{Evaluation, evaluate};
use posefuse::synth::SynthConfig;
use posefuse::{Config, Scene};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "posefuse", version, about = "Multi-view 3D human pose: 2D heat maps -> CRF -> belief propagation (GPU or CPU)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reconstruct 3D poses (the built-in synthetic scene unless --scene is given).
    Reconstruct(ReconstructArgs),
    /// List the GPU adapters wgpu sees and which one posefuse would use.
    Info,
    /// Time the CPU and GPU engines per stage on one scene, or BP on a shared/bench instance.
    Bench(BenchArgs),
    /// Reconstruct an evaluation dataset and score it (PCP, MPJPE) the way the paper does.
    Eval(EvalArgs),
    /// Write a synthetic scene to a folder that `reconstruct --scene` reads.
    Synth {
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        synth: SynthArgs,
    },
}

#[derive(Args, Clone)]
struct SynthArgs {
    /// People in the synthetic scene.
    #[arg(long, default_value_t = SynthConfig::default().people)]
    people: usize,
    /// Cameras around the synthetic scene.
    #[arg(long, default_value_t = SynthConfig::default().cameras)]
    cameras: usize,
    /// Frames (25 fps) of the synthetic scene.
    #[arg(long, default_value_t = SynthConfig::default().frames)]
    frames: usize,
    /// Seed of the synthetic scene (people, cameras, detector faults).
    #[arg(long, default_value_t = SynthConfig::default().seed)]
    scene_seed: u64,
}

impl SynthArgs {
    fn config(&self) -> SynthConfig {
        SynthConfig { people: self.people, cameras: self.cameras, frames: self.frames, seed: self.scene_seed, ..Default::default() }
    }
}

#[derive(Args, Clone)]
struct MethodArgs {
    /// Which factors: data (data term only, no BP), temporal, collision (each with data), all.
    #[arg(long, value_enum, default_value_t = Factors::All)]
    factors: Factors,
    /// Temporal message schedule.
    #[arg(long, value_enum, default_value_t = Schedule::Parallel)]
    schedule: Schedule,
    /// BP iterations.
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// Hypotheses per joint and frame (M), a multiple of 8 up to 128.
    #[arg(long, default_value_t = 64)]
    hypotheses: usize,
    /// Seed of the hypothesis sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Temporal factor sigma, metres. Default: 5 cm at 25 fps, scaled by (25 / fps)^2 (the
    /// constant-velocity residual scales with the square of the frame interval); the paper's
    /// 2 cm is a stronger prior (docs/DESIGN.md).
    #[arg(long)]
    temporal_sigma: Option<f32>,
    /// Temporal factor exponent p in exp(-r^p / (2 sigma^2)): 2 or 1.
    #[arg(long, default_value_t = 2)]
    temporal_power: u32,
    /// Collision factor: distance (metres) at which it is 1/2.
    #[arg(long, default_value_t = 0.10)]
    collision_centre: f32,
    /// Collision factor sharpness k, per metre.
    #[arg(long, default_value_t = 100.0)]
    collision_sharpness: f32,
    /// Message damping (log domain) for sweep and parallel; flooding is undamped.
    #[arg(long, default_value_t = 0.5)]
    damping: f32,
    /// Floor of the data term.
    #[arg(long, default_value_t = 1e-3)]
    data_floor: f32,
    /// Tracking: minimum bounding-box IoU between consecutive frames.
    #[arg(long, default_value_t = 0.7)]
    iou: f32,
    /// Cross-view matching: maximum mean distance between joint rays, metres.
    #[arg(long, default_value_t = 0.10)]
    ray_distance: f64,
    /// Frames per temporal window: longer clips run in windows overlapping by 1/8 of this
    /// (4 to 64 frames), so memory follows the window; 0: the whole clip at once.
    #[arg(long, default_value_t = posefuse::pipeline::DEFAULT_WINDOW)]
    window: usize,
    /// Frames of heat maps per chunk (rendered, uploaded, then dropped); 0: the default, 64.
    #[arg(long, default_value_t = 0)]
    chunk_frames: usize,
}

impl MethodArgs {
    /// The options for a clip recorded at `fps` frames per second.
    fn config(&self, fps: f32) -> Config {
        let mut c = Config::default();
        c.crf.factors = self.factors;
        c.crf.schedule = self.schedule;
        c.crf.iterations = self.iterations;
        c.crf.temporal_sigma_m = self.temporal_sigma.unwrap_or(c.crf.temporal_sigma_m * (25.0 / fps).powi(2));
        c.crf.temporal_power = self.temporal_power;
        c.crf.collision_centre_m = self.collision_centre;
        c.crf.collision_sharpness_per_m = self.collision_sharpness;
        c.crf.data_floor = self.data_floor;
        c.crf.damping = self.damping;
        c.hypotheses.m = self.hypotheses;
        c.hypotheses.seed = self.seed;
        c.association.iou_min = self.iou;
        c.association.ray_distance_m = self.ray_distance;
        c.chunk_frames = self.chunk_frames;
        c.window = self.window;
        c
    }
}

#[derive(Args)]
struct ReconstructArgs {
    /// A scene folder (as `posefuse synth` writes); default: the built-in synthetic scene.
    #[arg(long, conflicts_with = "detections")]
    scene: Option<PathBuf>,
    /// A calibration (VoxelPose .json, Anipose/Pose2Sim .toml), with --detections.
    #[arg(long, requires = "detections")]
    calib: Option<PathBuf>,
    /// An OpenPose JSON folder (one sub-folder per camera; BODY_25, COCO-18 or BlazePose 33).
    #[arg(long, requires = "calib")]
    detections: Option<PathBuf>,
    /// Frame rate of the recording (for TRC export).
    #[arg(long, default_value_t = 25.0)]
    fps: f32,
    /// Keypoint inputs: image pixels per heat-map cell.
    #[arg(long, default_value_t = posefuse::datasets::VIDEO_MAP_SCALE)]
    map_scale: f32,
    /// Keypoint inputs: Gaussian radius of a rendered keypoint, image pixels.
    #[arg(long, default_value_t = posefuse::datasets::VIDEO_SIGMA_PX)]
    peak_sigma: f32,
    #[command(flatten)]
    synth: SynthArgs,
    #[command(flatten)]
    method: MethodArgs,
    /// Where to write poses.json (default: in --out-dir).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which files to write into --out-dir: any of json, csv (Anipose columns), trc (one
    /// OpenSim file per person); formats in src/io/export.rs.
    #[arg(long, default_value = "json")]
    export: posefuse::io::export::Exports,
    /// Folder of the exports.
    #[arg(long, default_value = "posefuse-out")]
    out_dir: PathBuf,
    /// Reconstruct only frames A..B (inclusive, absolute frame numbers).
    #[arg(long, value_parser = parse_range)]
    frames_range: Option<(usize, usize)>,
    /// Print the summary as one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Which engine runs the data term and BP: gpu, cpu, or auto (the GPU on a hardware
    /// adapter, else the CPU with a notice saying why). WGPU_BACKEND and WGPU_ADAPTER_NAME pick
    /// the adapter.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Dataset {
    Shelf,
    Campus,
}

#[derive(Args)]
struct EvalArgs {
    dataset: Dataset,
    /// The dataset folder (e.g. ../shared/datasets/shelf).
    #[arg(long)]
    data: PathBuf,
    /// A calibration file to use instead of the dataset's own.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Ground truth to score against (default: the dataset's).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Score only frames A..B (inclusive); default: every frame the ground truth covers.
    /// Reconstruction always runs over every frame of the detections.
    #[arg(long, value_parser = parse_range)]
    frames: Option<(usize, usize)>,
    /// Campus only: simulate the 2D evidence with the synthetic detector model on Campus's
    /// real rig and ground truth (required: no real Campus detections are available).
    #[arg(long)]
    simulate: bool,
    /// Seed of the simulated evidence.
    #[arg(long, default_value_t = 1)]
    simulate_seed: u64,
    /// Also run the paper's Table II: data only, temporal + data, collision + data, all.
    #[arg(long)]
    ablation: bool,
    /// Write the poses here.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    #[command(flatten)]
    method: MethodArgs,
}

fn eval_json(e: &posefuse::eval::Evaluation) -> serde_json::Value {
    let per = |strict: bool| {
        let actors: serde_json::Map<String, serde_json::Value> = e
            .actors
            .iter()
            .map(|a| {
                let p = if strict { &a.strict } else { &a.mean_endpoint };
                (format!("{}", a.id + 1), serde_json::to_value(p).unwrap())
            })
            .collect();
        let (avg, w) = if strict { (e.strict_average, e.strict_weighted) } else { (e.mean_endpoint_average, e.mean_endpoint_weighted) };
        serde_json::json!({"average": avg, "weighted_average": w, "actors": actors})
    };
    serde_json::json!({"mean_endpoint": per(false), "strict": per(true), "mpjpe_m": e.mpjpe_m, "frames": e.frames})
}

fn eval_cmd(a: EvalArgs) -> Result<()> {
    let scene = match a.dataset {
        Dataset::Shelf => posefuse::datasets::shelf(&a.data, a.calib.as_deref(), a.gt.as_deref())?,
        Dataset::Campus if !a.simulate => anyhow::bail!(
            "no real 2D detections are available for Campus; --simulate runs its real rig and ground truth with simulated evidence"
        ),
        Dataset::Campus => posefuse::datasets::campus_simulated(&a.data, a.calib.as_deref(), a.gt.as_deref(), a.simulate_seed)?,
    };
    let dataset = if a.dataset == Dataset::Shelf { "shelf" } else { "campus" };
    let simulated = a.dataset == Dataset::Campus;
    // Simulated evidence follows the ground truth's own joints: no head convention applies.
    let head_dz = if simulated { 0.0 } else { 0.10 };
    let gt = scene.gt.clone().ok_or_else(|| anyhow::anyhow!("{}: no ground truth found (use --gt FILE)", a.data.display()))?;
    let (g0, g1) = (gt.frames.iter().map(|f| f.frame).min().unwrap_or(0), gt.frames.iter().map(|f| f.frame).max().unwrap_or(0));
    let range = a.frames.unwrap_or((g0, g1));
    let (s0, s1) = (scene.first_frame(), scene.first_frame() + scene.frames() - 1);
    if range.0 > range.1 || range.0 < s0.max(g0) || range.1 > s1.min(g1) {
        anyhow::bail!("--frames {}..{} is outside the data: detections cover {s0}..{s1}, the ground truth {g0}..{g1}", range.0, range.1);
    }
    let cfg = a.method.config(scene.fps);
    cfg.check()?;
    let mut engine = engine(a.backend)?;
    let rec = posefuse::reconstruct(&scene, &cfg, engine.as_mut())?;
    if let Some(out) = &a.out {
        posefuse::io::poses_json::write(out, &rec.poses, &cfg)?;
    }
    let s = posefuse::eval::score(&gt, &rec.poses, range, head_dz);
    let mut ablation = Vec::new();
    if a.ablation {
        for f in [Factors::Data, Factors::Temporal, Factors::Collision, Factors::All] {
            let mut c = cfg.clone();
            c.crf.factors = f;
            let r = if f == cfg.crf.factors { rec.clone() } else { posefuse::reconstruct(&scene, &c, engine.as_mut())? };
            ablation.push((f, posefuse::eval::score(&gt, &r.poses, range, head_dz)));
        }
    }
    if a.json {
        let timings: serde_json::Map<String, serde_json::Value> = rec.timings.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
        let mut v = serde_json::json!({
            "dataset": dataset,
            "evidence": if simulated { "SIMULATED by the synthetic detector model: not comparable with published numbers" } else { "real OpenPose BODY_25 detections" },
            "frames_evaluated": [range.0, range.1],
            "frames": s.fixed.frames,
            "people": rec.people,
            "backend": rec.backend,
            "head_convention": if simulated { "none (simulated evidence)" } else { "neck and top head raised 10 cm (the paper's)" },
            "pcp": eval_json(&s.fixed)["mean_endpoint"].clone(),
            "mpjpe_m": s.fixed.mpjpe_m,
            "learned_head_offset": {"offsets_m": {"bottom_head": s.learned_offsets[0], "top_head": s.learned_offsets[1]}, "scores": eval_json(&s.learned)},
            "no_head_offset": eval_json(&s.raw),
            "timings_s": timings,
        });
        v["pcp"] = serde_json::json!({"mean_endpoint": eval_json(&s.fixed)["mean_endpoint"], "strict": eval_json(&s.fixed)["strict"]});
        if a.ablation {
            v["ablation"] = ablation.iter().map(|(f, sc)| (format!("{f:?}").to_lowercase(), eval_json(&sc.fixed))).collect::<serde_json::Map<_, _>>().into();
        }
        println!("{v}");
        return Ok(());
    }
    if simulated {
        println!("NOTE: the 2D evidence is SIMULATED (synthetic detector model on Campus's real cameras and ground truth); these numbers are not comparable with published Campus results.");
    }
    println!("posefuse eval {dataset}: frames {}..{} scored ({} frames; reconstruction over {s0}..{s1}), {} people found, backend {}", range.0, range.1, s.fixed.frames, rec.people, rec.backend);
    let conv = if simulated { "no head offset (simulated evidence)" } else { "neck and top head raised 10 cm (the paper's convention)" };
    println!("PCP, mean-endpoint (as mvpose and VoxelPose compute it); {conv}:");
    print!("{}", posefuse::eval::table(&s.fixed, false));
    println!("PCP, strict (both endpoints within half the limb length); same convention:");
    print!("{}", posefuse::eval::table(&s.fixed, true));
    println!(
        "With a head/neck offset learned two-fold on disjoint halves of the scored frames (bottom head {:+.3?} m, top head {:+.3?} m): mean-endpoint {:.2}, strict {:.2}",
        s.learned_offsets[0], s.learned_offsets[1], s.learned.mean_endpoint_average, s.learned.strict_average
    );
    println!("With no head/neck offset: mean-endpoint {:.2}, strict {:.2}", s.raw.mean_endpoint_average, s.raw.strict_average);
    println!("MPJPE {:.1} mm   paper, Table I average: Shelf 88.92, Campus 85.15", s.fixed.mpjpe_m * 1000.0);
    let stages: Vec<String> = rec.timings.iter().map(|(n, t)| format!("{n} {t:.2}")).collect();
    println!("seconds: {}", stages.join("   "));
    if a.ablation {
        println!("Table II (mean-endpoint PCP, all parts; 10 cm convention):");
        println!("  {:<8}{:>9}{:>14}{:>14}{:>9}", "", "Data", "Temp + Data", "Col + Data", "All");
        let ids: Vec<usize> = ablation[0].1.fixed.actors.iter().map(|x| x.id).collect();
        for (i, id) in ids.iter().enumerate() {
            let v: Vec<f64> = ablation.iter().map(|(_, sc)| sc.fixed.actors[i].mean_endpoint.all).collect();
            println!("  Actor{:<3}{:>9.2}{:>14.2}{:>14.2}{:>9.2}", id + 1, v[0], v[1], v[2], v[3]);
        }
        let v: Vec<f64> = ablation.iter().map(|(_, sc)| sc.fixed.mean_endpoint_average).collect();
        println!("  {:<8}{:>9.2}{:>14.2}{:>14.2}{:>9.2}", "Average", v[0], v[1], v[2], v[3]);
    }
    Ok(())
}

#[derive(Args)]
struct BenchArgs {
    /// A shared/bench instance (.npz): time BP alone on it, with that folder's factor graph.
    #[arg(long)]
    instance: Option<PathBuf>,
    /// Reference beliefs (.npz with `marg`) to compare the instance's beliefs with.
    #[arg(long, requires = "instance")]
    reference: Option<PathBuf>,
    /// Timed runs (after one warm-up); the median is reported.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Engines to time: auto (CPU, and the GPU when an adapter exists), cpu or gpu.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    #[arg(long)]
    json: bool,
    /// A scene folder to time; default: the built-in synthetic scene.
    #[arg(long)]
    scene: Option<PathBuf>,
    #[command(flatten)]
    synth: SynthArgs,
    #[command(flatten)]
    method: MethodArgs,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Backend {
    Auto,
    Gpu,
    Cpu,
}

fn engine(backend: Backend) -> Result<Box<dyn posefuse::bp::Engine>> {
    Ok(match backend {
        Backend::Cpu => Box::new(posefuse::bp::cpu::CpuEngine::new()),
        Backend::Gpu => Box::new(posefuse::bp::gpu::GpuEngine::new()?),
        // A software adapter (lavapipe, llvmpipe) is CPU code slower than the CPU engine, so
        // auto takes the GPU engine only on a hardware adapter; --backend gpu forces it.
        Backend::Auto => match posefuse::bp::gpu::GpuEngine::new() {
            Ok(e) if !e.is_software() => Box::new(e),
            Ok(e) => {
                eprintln!("posefuse: using the CPU engine: the only GPU adapter is a software one ({}); --backend gpu uses it anyway", e.adapter_name());
                Box::new(posefuse::bp::cpu::CpuEngine::new())
            }
            Err(e) => {
                eprintln!("posefuse: using the CPU engine: {e}");
                Box::new(posefuse::bp::cpu::CpuEngine::new())
            }
        },
    })
}

fn info() -> Result<()> {
    let (list, pick) = posefuse::gpu::adapters();
    if list.is_empty() {
        println!("no GPU adapter found; the CPU engine will be used (for a software Vulkan driver: apt-get install mesa-vulkan-drivers libvulkan1)");
    }
    for (i, a) in list.iter().enumerate() {
        let mark = if Some(i) == pick { "*" } else { " " };
        println!("{mark} [{i}] {} ({}, {}) driver: {}", a.name, a.backend, a.device_type, a.driver);
        println!(
            "      max storage binding {} MiB, max buffer {} MiB, workgroups/dim {}, workgroup memory {} KiB, storage buffers/stage {}",
            a.max_storage_buffer_binding_size >> 20,
            a.max_buffer_size >> 20,
            a.max_compute_workgroups_per_dimension,
            a.max_compute_workgroup_storage_size >> 10,
            a.max_storage_buffers_per_shader_stage
        );
    }
    if let Some(i) = pick {
        println!("posefuse would use [{i}] {} (WGPU_BACKEND, WGPU_ADAPTER_NAME and WGPU_POWER_PREF change the choice)", list[i].name);
    }
    Ok(())
}

/// "A..B" (inclusive) or a single frame "A".
fn parse_range(s: &str) -> Result<(usize, usize), String> {
    let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("{s:?} is not a frame range like 300..449"));
    match s.split_once("..") {
        Some((a, b)) => Ok((num(a)?, num(b.trim_start_matches('='))?)),
        None => num(s).map(|a| (a, a)),
    }
}

fn load_scene(scene: &Option<PathBuf>, synth: &SynthArgs) -> Result<Scene> {
    Ok(match scene {
        // A Shelf-style folder (BODY_25 peaks with a VoxelPose calibration), or a scene folder.
        Some(dir) if dir.join("shelf_detections_body25.json.gz").exists() => posefuse::datasets::shelf(dir, None, None)?,
        Some(dir) => posefuse::io::scene_dir::read(dir)?,
        None => {
            let cfg = synth.config();
            cfg.check()?;
            posefuse::synth::generate(&cfg)
        }
    })
}

fn print_table(scene: &Scene, rec: &posefuse::Reconstruction, eval: Option<&Evaluation>, written: &[PathBuf]) {
    println!("posefuse reconstruct: {}", scene.name);
    println!("  people {}   frames {}   cameras {}   backend {}", rec.people, scene.frames(), scene.cameras.len(), rec.backend);
    if let Some(e) = eval {
        println!("  PCP mean-endpoint {:6.2} %   strict {:6.2} %   (actors averaged)   MPJPE {:.1} mm", e.mean_endpoint_average, e.strict_average, e.mpjpe_m * 1000.0);
    }
    let total: f64 = rec.timings.iter().map(|t| t.1).sum();
    let stages: Vec<String> = rec.timings.iter().map(|(n, s)| format!("{n} {s:.3}")).collect();
    println!("  seconds: {}   total {total:.3}", stages.join("   "));
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("  written: {}", names.join(", "));
}

fn reconstruct(a: ReconstructArgs) -> Result<()> {
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().context("setting the thread count")?;
    }
    let mut scene = match (&a.calib, &a.detections) {
        (Some(c), Some(d)) => posefuse::datasets::keypoint_scene(c, d, a.fps, a.map_scale, a.peak_sigma)?,
        _ => load_scene(&a.scene, &a.synth)?,
    };
    if let Some((first, last)) = a.frames_range {
        scene = scene.select_frames(first, last)?;
    }
    let cfg = a.method.config(scene.fps);
    cfg.check()?;
    let mut engine = engine(a.backend)?;
    let rec = posefuse::reconstruct(&scene, &cfg, engine.as_mut())?;
    let written = posefuse::io::export::write_all(&a.out_dir, a.out.as_deref(), a.export, &rec.poses, &cfg, scene.fps)?;
    let eval = scene.gt.as_ref().map(|gt| evaluate(gt, &rec.poses, None, None));
    // Without ground truth: the measures of src/motion.rs (bones, jitter, reprojection).
    let motion = if eval.is_none() { Some((posefuse::motion::motion(&rec.poses), posefuse::motion::reprojection_error(&scene, &rec.poses, 0.3))) } else { None };
    if a.json {
        let timings: serde_json::Map<String, serde_json::Value> = rec.timings.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
        let summary = serde_json::json!({
            "scene": scene.name,
            "frames": scene.frames(),
            "people": rec.people,
            "cameras": scene.cameras.len(),
            "backend": rec.backend,
            "pcp": eval.as_ref().map(|e| serde_json::json!({"mean_endpoint": e.mean_endpoint_average, "strict": e.strict_average})),
            "mpjpe_m": eval.as_ref().map(|e| e.mpjpe_m),
            "timings_s": timings,
            "written": written,
            "motion": motion.as_ref().map(|(m, _)| serde_json::to_value(m).unwrap()),
            "reprojection_px": motion.as_ref().map(|(_, r)| *r),
        });
        println!("{summary}");
    } else {
        print_table(&scene, &rec, eval.as_ref(), &written);
        if let Some((people, reproj)) = &motion {
            for m in people {
                let bones: Vec<String> = m.bones.iter().map(|b| format!("{} {:.0}+-{:.0}", b.name, b.median_mm, b.std_mm)).collect();
                let worst = m.bones.iter().map(|b| b.max_over_median).fold(0.0, f64::max);
                println!("  person {} ({} frames): bones (median+-std mm) {}", m.person, m.frames, bones.join(", "));
                println!("    jitter {:.2} mm (median |second difference|), longest bone {:.2}x its median", m.jitter_mm, worst);
            }
            println!("  reprojection error {reproj:.1} px (mean, limb joints, detections with score >= 0.3)");
        }
    }
    Ok(())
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

fn bench(a: BenchArgs) -> Result<()> {
    let machine = posefuse::bench::machine();
    if let Some(path) = &a.instance {
        let inst = posefuse::io::bench_instance::read(path)?;
        let reference = a.reference.as_ref().map(|r| posefuse::io::bench_instance::read_reference(r, &inst)).transpose()?;
        let mut engine = match a.backend {
            Backend::Gpu => engine(Backend::Gpu)?,
            _ => engine(Backend::Cpu)?,
        };
        let run = posefuse::bench::run_instance(&inst, engine.as_mut(), a.repeat.max(1), reference.as_deref())?;
        if a.json {
            let mut v = serde_json::to_value(&run)?;
            v["machine"] = machine.into();
            v["backend"] = engine.backend().into();
            println!("{v}");
        } else {
            println!("posefuse bench --instance {} ({} frames, {})", path.display(), inst.frames, engine.backend());
            println!("  bp_s {:.3} (median of {}: {:?})   evaluations {:.3e}   {:.2e} evaluations/s", run.bp_s, run.runs_s.len(), run.runs_s.iter().map(|s| (s * 1000.0).round() / 1000.0).collect::<Vec<_>>(), run.evaluations, run.evaluations / run.bp_s);
            println!("  mean_error_m {:.4}", run.mean_error_m);
            if let (Some(d), Some(g)) = (run.max_abs_belief_diff, run.argmax_agreement) {
                println!("  max_abs_belief_diff {d:.2e}   argmax_agreement {:.4}", g);
            }
            println!("  machine: {machine}");
        }
        return Ok(());
    }
    let scene = load_scene(&a.scene, &a.synth)?;
    let cfg = a.method.config(scene.fps);
    let mut report = serde_json::Map::new();
    let mut rows = Vec::new();
    let mut evals = 0.0;
    for which in [Backend::Cpu, Backend::Gpu] {
        if a.backend != Backend::Auto && a.backend != which {
            continue;
        }
        let mut e = match posefuse::bp::gpu::GpuEngine::new() {
            Ok(g) if which == Backend::Gpu => Box::new(g) as Box<dyn posefuse::bp::Engine>,
            Err(err) if which == Backend::Gpu => {
                if a.backend == Backend::Gpu {
                    return Err(err.into());
                }
                eprintln!("posefuse bench: no GPU timing: {err}");
                report.insert("gpu".into(), serde_json::json!({"bp_s": null, "reason": err.to_string()}));
                continue;
            }
            _ => Box::new(posefuse::bp::cpu::CpuEngine::new()),
        };
        posefuse::reconstruct(&scene, &cfg, e.as_mut())?; // warm-up: pipeline compilation, caches
        let runs: Vec<_> = (0..a.repeat.max(1)).map(|_| posefuse::reconstruct(&scene, &cfg, e.as_mut())).collect::<Result<_, _>>()?;
        let stages = median_stages(&runs);
        let pfs = posefuse::associate::associate(&scene, &cfg.association);
        let graph = posefuse::crf::Graph::build(&pfs, scene.frames(), cfg.hypotheses.m, cfg.crf.factors);
        evals = posefuse::bench::evaluations(&graph, &cfg.crf);
        let total: f64 = stages.iter().map(|s| s.1).sum();
        let bp = stages.iter().find(|s| s.0 == "bp").map_or(0.0, |s| s.1);
        let key = if which == Backend::Cpu { "cpu" } else { "gpu" };
        let st: serde_json::Map<String, serde_json::Value> = stages.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
        report.insert(key.into(), serde_json::json!({"backend": e.backend(), "bp_s": bp, "total_s": total, "stages_s": st, "frames_per_s": scene.frames() as f64 / total, "evaluations_per_s": evals / bp}));
        rows.push((e.backend(), stages, total, bp));
    }
    let floor = posefuse::bench::measure_floor();
    let ops = evals * posefuse::bench::OPS_PER_EVALUATION;
    let cpu_bp = rows.first().map(|r| r.3);
    report.insert("frames".into(), scene.frames().into());
    report.insert("evaluations".into(), evals.into());
    report.insert("ops".into(), ops.into());
    report.insert("floor_ops_per_s".into(), floor.into());
    report.insert("machine".into(), machine.clone().into());
    if let Some(first) = rows.first() {
        report.insert("frames_per_s".into(), (scene.frames() as f64 / first.2).into());
    }
    if let Some(bp) = cpu_bp {
        report.insert("cpu_bp_over_floor".into(), (bp / (ops / floor)).into());
    }
    report.entry("gpu").or_insert(serde_json::json!({"bp_s": null}));
    if a.json {
        println!("{}", serde_json::Value::Object(report));
        return Ok(());
    }
    println!("posefuse bench: {} ({} frames), {machine}", scene.name, scene.frames());
    for (name, stages, total, bp) in &rows {
        let s: Vec<String> = stages.iter().map(|(n, t)| format!("{n} {t:.3}")).collect();
        println!("  {name}: {}   total {total:.3} s   {:.1} frames/s   BP {:.2e} evaluations/s", s.join("   "), scene.frames() as f64 / total, evals / bp);
    }
    if rows.len() == 2 {
        println!("  CPU/GPU time ratio: BP {:.2}, total {:.2}", rows[0].3 / rows[1].3, rows[0].2 / rows[1].2);
    }
    println!("  BP work: {evals:.3e} evaluations x {} ops = {ops:.3e} ops; measured floor {floor:.3e} ops/s", posefuse::bench::OPS_PER_EVALUATION);
    if let Some(bp) = cpu_bp {
        println!("  CPU BP takes {:.2}x the floor's time ({:.3} s vs {:.3} s)", bp / (ops / floor), bp, ops / floor);
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        // Mesa's device-select layer prints "XDG_RUNTIME_DIR is invalid" on headless machines;
        // posefuse picks the adapter itself. SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    match cli.command {
        Command::Reconstruct(a) => reconstruct(a),
        Command::Info => info(),
        Command::Bench(a) => bench(a),
        Command::Eval(a) => eval_cmd(a),
        Command::Synth { out, synth } => {
            let cfg = synth.config();
            cfg.check()?;
            let scene = posefuse::synth::generate(&cfg);
            posefuse::io::scene_dir::write(&out, &scene)?;
            println!("wrote {} ({} frames, {} cameras) to {}", scene.name, scene.frames(), scene.cameras.len(), out.display());
            Ok(())
        }
    }
}
