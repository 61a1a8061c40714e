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
    /// Temporal factor sigma, metres.
    #[arg(long, default_value_t = 0.02)]
    temporal_sigma: f32,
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
    /// Frames of heat maps per upload to the engine (0: all at once).
    #[arg(long, default_value_t = 0)]
    chunk_frames: usize,
}

impl MethodArgs {
    fn config(&self) -> Config {
        let mut c = Config::default();
        c.crf.factors = self.factors;
        c.crf.schedule = self.schedule;
        c.crf.iterations = self.iterations;
        c.crf.temporal_sigma_m = self.temporal_sigma;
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
        c
    }
}

#[derive(Args)]
struct ReconstructArgs {
    /// A scene folder (as `posefuse synth` writes); default: the built-in synthetic scene.
    #[arg(long)]
    scene: Option<PathBuf>,
    #[command(flatten)]
    synth: SynthArgs,
    #[command(flatten)]
    method: MethodArgs,
    /// Where to write the poses.
    #[arg(long, default_value = "posefuse-out/poses.json")]
    out: PathBuf,
    /// Reconstruct only frames A..B (inclusive, absolute frame numbers).
    #[arg(long, value_parser = parse_range)]
    frames_range: Option<(usize, usize)>,
    /// Print the summary as one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Which engine runs the data term and BP: gpu, cpu, or auto (the GPU when an adapter
    /// exists, else the CPU with a notice). WGPU_BACKEND and WGPU_ADAPTER_NAME pick the adapter.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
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
        Backend::Auto => match posefuse::bp::gpu::GpuEngine::new() {
            Ok(e) => Box::new(e),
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
        Some(dir) => posefuse::io::scene_dir::read(dir)?,
        None => {
            let cfg = synth.config();
            cfg.check()?;
            posefuse::synth::generate(&cfg)
        }
    })
}

fn print_table(scene: &Scene, rec: &posefuse::Reconstruction, eval: Option<&Evaluation>, out: &std::path::Path) {
    println!("posefuse reconstruct: {}", scene.name);
    println!("  people {}   frames {}   cameras {}   backend {}", rec.people, scene.frames(), scene.cameras.len(), rec.backend);
    if let Some(e) = eval {
        println!("  PCP mean-endpoint {:6.2} %   strict {:6.2} %   (actors averaged)   MPJPE {:.1} mm", e.mean_endpoint_average, e.strict_average, e.mpjpe_m * 1000.0);
    }
    let total: f64 = rec.timings.iter().map(|t| t.1).sum();
    let stages: Vec<String> = rec.timings.iter().map(|(n, s)| format!("{n} {s:.3}")).collect();
    println!("  seconds: {}   total {total:.3}", stages.join("   "));
    println!("  poses written to {}", out.display());
}

fn reconstruct(a: ReconstructArgs) -> Result<()> {
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().context("setting the thread count")?;
    }
    let mut scene = load_scene(&a.scene, &a.synth)?;
    if let Some((first, last)) = a.frames_range {
        scene = scene.select_frames(first, last)?;
    }
    let cfg = a.method.config();
    let mut engine = engine(a.backend)?;
    let rec = posefuse::reconstruct(&scene, &cfg, engine.as_mut())?;
    posefuse::io::poses_json::write(&a.out, &rec.poses, &cfg)?;
    let eval = scene.gt.as_ref().map(|gt| evaluate(gt, &rec.poses, None, None));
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
            "out": a.out,
        });
        println!("{summary}");
    } else {
        print_table(&scene, &rec, eval.as_ref(), &a.out);
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Reconstruct(a) => reconstruct(a),
        Command::Info => info(),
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
