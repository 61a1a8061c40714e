//! The posefuse command line: reconstruct | synth | eval | bench | info.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use posefuse::crf::{Factors, Schedule};
use posefuse::eval::{Evaluation, evaluate};
use posefuse::synth::SynthConfig;
use posefuse::{Config, Scene};

mod cli;
use cli::bench::BenchArgs;
use cli::eval::EvalArgs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// `--quiet`: no progress bars and no notices (errors, and the library's warnings about the
/// data, still print).
static QUIET: AtomicBool = AtomicBool::new(false);

/// A notice on stderr, unless `--quiet`.
macro_rules! note {
    ($($t:tt)*) => {
        if !QUIET.load(Ordering::Relaxed) {
            eprintln!($($t)*);
        }
    };
}

/// `posefuse::reconstruct` with a progress bar on stderr, labelled `what` (may be empty);
/// hidden with --quiet, with --json, and when stdout is not a terminal (a pipe, a log, CI).
fn reconstruct_shown(scene: &Scene, cfg: &Config, engine: &mut dyn posefuse::bp::Engine, json: bool, what: &str) -> posefuse::Result<posefuse::Reconstruction> {
    let bar = if json || QUIET.load(Ordering::Relaxed) || !std::io::stdout().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(1);
        bar.set_style(indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} steps, {elapsed} (eta {eta})").unwrap().progress_chars("=> "));
        bar
    };
    let label = if what.is_empty() { String::new() } else { format!("{what}, ") };
    let rec = posefuse::reconstruct_with_progress(scene, cfg, engine, &mut |p| {
        bar.set_length(p.total);
        bar.set_position(p.done);
        bar.set_message(format!("{label}window {}/{}", p.window + 1, p.windows));
    });
    bar.finish_and_clear();
    rec
}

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
    /// Message damping (log domain) for sweep and parallel; flooding is undamped. The chain
    /// blocks converge without it (docs/DESIGN.md).
    #[arg(long, default_value_t = 0.0)]
    damping: f32,
    /// Temporal factors per block of the parallel schedule: each block is solved exactly, the
    /// blocks of a chain exchange messages once an iteration.
    #[arg(long, default_value_t = 16)]
    block: usize,
    /// Floor of the data term.
    #[arg(long, default_value_t = 1e-3)]
    data_floor: f32,
    /// Tracking: minimum bounding-box IoU between consecutive frames.
    #[arg(long, default_value_t = 0.7)]
    iou: f32,
    /// Cross-view matching: maximum mean distance between joint rays, metres.
    #[arg(long, default_value_t = 0.10)]
    ray_distance: f64,
    /// Identities: an identity starting within this many frames of one that ended, near
    /// where it ended, continues it (src/identities.rs); 0 keeps association's identities.
    #[arg(long, default_value_t = posefuse::identities::MAX_GAP_FRAMES)]
    stitch_gap: usize,
    /// Frames per temporal window: longer clips run in windows overlapping by 1/8 of this
    /// (4 to 64 frames), so memory follows the window; 0: the whole clip at once.
    #[arg(long, default_value_t = posefuse::config::DEFAULT_WINDOW)]
    window: usize,
    /// Frames of heat maps per chunk (rendered, uploaded, then dropped); 0: the default, 64.
    #[arg(long, default_value_t = 0)]
    chunk_frames: usize,
}

impl MethodArgs {
    /// The options for a clip recorded at `fps` frames per second.
    fn config(&self, fps: f32) -> Config {
        let mut c = Config::for_frame_rate(fps);
        c.crf.factors = self.factors;
        c.crf.schedule = self.schedule;
        c.crf.iterations = self.iterations;
        c.crf.temporal_sigma_m = self.temporal_sigma.unwrap_or(c.crf.temporal_sigma_m);
        c.crf.temporal_power = self.temporal_power;
        c.crf.collision_centre_m = self.collision_centre;
        c.crf.collision_sharpness_per_m = self.collision_sharpness;
        c.crf.data_floor = self.data_floor;
        c.crf.damping = self.damping;
        c.crf.block_factors = self.block;
        c.hypotheses.m = self.hypotheses;
        c.hypotheses.seed = self.seed;
        c.association.iou_min = self.iou;
        c.association.ray_distance_m = self.ray_distance;
        c.tracking.stitch_gap_frames = self.stitch_gap;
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
    /// A calibration (VoxelPose .json, Anipose/Pose2Sim .toml, Qualisys .qca.txt, EasyMocap
    /// intri.yml / extri.yml), with --detections.
    #[arg(long, requires = "detections")]
    calib: Option<PathBuf>,
    /// A keypoint folder: one sub-folder per camera, one file per frame (OpenPose JSON with
    /// BODY_25, COCO-18, COCO-17 or BlazePose 33; MMPose / RTMPose COCO-17 predictions).
    #[arg(long, requires = "calib")]
    detections: Option<PathBuf>,
    /// With --detections: OpenPose's --write_heatmaps PNGs of the same run (one sub-folder per
    /// camera), used as the data term's evidence instead of Gaussians at the keypoints.
    #[arg(long, requires = "detections")]
    heatmaps: Option<PathBuf>,
    /// Frame rate of a keypoint recording, frames per second (the temporal prior and the TRC
    /// timestamps follow it). Default: from a video_info.json or a Pose2Sim Config.toml in
    /// the detections folder or its parent, else 25 (with a notice).
    #[arg(long)]
    fps: Option<f32>,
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
    /// Write pictures of the skeletons projected onto every camera's heat maps into this
    /// folder (frame_<n>.png, the cameras side by side, one colour per person).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// With --overlay: one picture every N frames.
    #[arg(long, default_value_t = 10)]
    overlay_every: usize,
    /// With --overlay: draw on the video's own frames from this folder (one sub-folder per
    /// camera, one numbered PNG/JPEG per frame) instead of the heat maps.
    #[arg(long, requires = "overlay")]
    overlay_images: Option<PathBuf>,
    /// The number in the name of frame 0's image (ffmpeg's %06d starts at 1).
    #[arg(long, default_value_t = 1)]
    overlay_image_start: usize,
    /// Reconstruct only frames A..B (inclusive, absolute frame numbers).
    #[arg(long, value_parser = parse_range)]
    frames_range: Option<(usize, usize)>,
    /// Print the summary as one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// No progress bar and no notices.
    #[arg(long, short)]
    quiet: bool,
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
                note!("posefuse: using the CPU engine: the only GPU adapter is a software one ({}); --backend gpu uses it anyway", e.adapter_name());
                Box::new(posefuse::bp::cpu::CpuEngine::new())
            }
            Err(e) => {
                note!("posefuse: using the CPU engine: {e}");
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
    println!("  people {}   frames {}   cameras {}   backend {}", rec.people, scene.frames, scene.cameras.len(), rec.backend);
    if let Some(e) = eval {
        println!("  PCP mean-endpoint {:6.2} %   strict {:6.2} %   (actors averaged)   MPJPE {:.1} mm", e.mean_endpoint_average, e.strict_average, e.mpjpe_m * 1000.0);
    }
    let total: f64 = rec.timings.iter().map(|t| t.1).sum();
    let stages: Vec<String> = rec.timings.iter().map(|(n, s)| format!("{n} {s:.3}")).collect();
    println!("  seconds: {}   total {total:.3}", stages.join("   "));
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("  written: {}", names.join(", "));
}

/// The frame rate of a keypoint folder: `--fps`, else the recording's metadata, else 25.
fn keypoint_fps(given: Option<f32>, detections: &Path) -> Result<f32> {
    if let Some(fps) = given {
        anyhow::ensure!(fps.is_finite() && fps > 0.0, "--fps must be a positive number of frames per second, got {fps}");
        return Ok(fps);
    }
    Ok(match posefuse::io::frame_rate::detect(detections)? {
        Some((fps, from)) => {
            note!("posefuse: {fps} fps, from {}", from.display());
            fps
        }
        None => {
            note!("posefuse: no frame rate found next to {}; assuming 25 fps (pass --fps)", detections.display());
            25.0
        }
    })
}

fn reconstruct(a: ReconstructArgs) -> Result<()> {
    QUIET.store(a.quiet, Ordering::Relaxed);
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().context("setting the thread count")?;
    }
    let mut scene = match (&a.calib, &a.detections) {
        (Some(c), Some(d)) => posefuse::datasets::keypoint_scene_with_heatmaps(c, d, a.heatmaps.as_deref(), keypoint_fps(a.fps, d)?, a.map_scale, a.peak_sigma)?,
        _ => load_scene(&a.scene, &a.synth)?,
    };
    if let Some((first, last)) = a.frames_range {
        scene = scene.select_frames(first, last)?;
    }
    let cfg = a.method.config(scene.fps);
    cfg.check()?;
    let mut engine = engine(a.backend)?;
    let rec = reconstruct_shown(&scene, &cfg, engine.as_mut(), a.json, "")?;
    let evidence = a.export.csv.then(|| posefuse::motion::joint_evidence(&scene, &rec.poses, 0.3));
    let mut written = posefuse::io::export::write_all(&a.out_dir, a.out.as_deref(), a.export, &rec.poses, evidence.as_deref(), &cfg, scene.fps)?;
    if let Some(dir) = &a.overlay {
        let images = a.overlay_images.as_deref().map(|d| posefuse::overlay::Frames::scan(d, scene.cameras.len(), a.overlay_image_start)).transpose()?;
        let pictures = posefuse::overlay::write(dir, &scene, &rec.poses, a.overlay_every, images.as_ref())?;
        note!("posefuse: {} overlay pictures in {}", pictures.len(), dir.display());
        written.push(dir.clone());
    }
    let eval = scene.gt.as_ref().map(|gt| evaluate(gt, &rec.poses, None, None));
    // Without ground truth: the measures of src/motion.rs (bones, jitter, reprojection).
    let motion = if eval.is_none() { Some((posefuse::motion::motion(&rec.poses), posefuse::motion::reprojection(&scene, &rec.poses, 0.3, 0))) } else { None };
    if a.json {
        let timings: serde_json::Map<String, serde_json::Value> = rec.timings.iter().map(|(n, s)| (n.to_string(), (*s).into())).collect();
        let summary = serde_json::json!({
            "scene": scene.name,
            "frames": scene.frames,
            "people": rec.people,
            "cameras": scene.cameras.len(),
            "backend": rec.backend,
            "pcp": eval.as_ref().map(|e| serde_json::json!({"mean_endpoint": e.mean_endpoint_average, "strict": e.strict_average})),
            "mpjpe_m": eval.as_ref().map(|e| e.mpjpe_m),
            "timings_s": timings,
            "written": written,
            "motion": motion.as_ref().map(|(m, _)| serde_json::to_value(m).unwrap()),
            "reprojection": motion.as_ref().map(|(_, r)| serde_json::to_value(r).unwrap()),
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
            let cams: Vec<String> = reproj.per_camera_median_px.iter().map(|e| format!("{e:.1}")).collect();
            println!(
                "  reprojection error (limb joints, detections with score >= 0.3): median {:.1} px (per camera {}), mean {:.1} px",
                reproj.median_px,
                cams.join(" / "),
                reproj.mean_px
            );
        }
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
        Command::Bench(a) => cli::bench::bench(a),
        Command::Eval(a) => cli::eval::eval_cmd(a),
        Command::Synth { out, synth } => {
            let cfg = synth.config();
            cfg.check()?;
            let scene = posefuse::synth::generate(&cfg);
            posefuse::io::scene_dir::write(&out, &scene)?;
            println!("wrote {} ({} frames, {} cameras) to {}", scene.name, scene.frames, scene.cameras.len(), out.display());
            Ok(())
        }
    }
}
