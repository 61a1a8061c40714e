//! The posefuse command line: reconstruct | batch | detect | live | verify | info | bench | eval |
//! synth.
//! It parses options and prints; the library decides. Library notices arrive through `log`: shown as
//! `posefuse: ...` lines, the informational ones hidden by `--quiet`. An error is one line,
//! whatever RUST_BACKTRACE says; POSEFUSE_BACKTRACE=1 adds the backtrace.

use anyhow::Result;

/// glibc's allocator kept the 2D network's per-frame outputs (1.5 MB a camera-frame, freed after
/// their peaks are read) as heap it never reused or returned: `detect` grew by that much a
/// frame (374 MB at 100 camera-frames, 520 MB at 200); mimalloc stays flat.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;

mod cli;

#[derive(Parser)]
#[command(name = "posefuse", version, about = "Multi-view 3D human pose: 2D heat maps -> CRF -> belief propagation (GPU or CPU)")]
struct Cli {
    /// No progress bar and no notices (warnings and errors still print).
    #[arg(long, short, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reconstruct 3D poses (the built-in synthetic scene unless an input is given).
    Reconstruct(cli::reconstruct::ReconstructArgs),
    /// Reconstruct the recordings of a manifest, or a cluster job's shard of them.
    Batch(cli::batch::BatchArgs),
    /// Run only the 2D network on every camera's video; write the keypoint folders --detections reads.
    Detect(cli::detect::DetectArgs),
    /// Follow a keypoint folder while a detector writes it; append each frame's poses when final.
    Live(cli::live::LiveArgs),
    /// Run the CPU and GPU engines on the same input and check that they agree.
    Verify(cli::verify::VerifyArgs),
    /// List the GPU adapters wgpu sees and which one posefuse would use.
    Info,
    /// Time the CPU and GPU engines per stage on one scene, or BP on a shared/bench instance.
    Bench(cli::bench::BenchArgs),
    /// Reconstruct an evaluation dataset and score it (PCP, MPJPE) the way the paper does.
    Eval(cli::eval::EvalArgs),
    /// Write a synthetic scene to a folder that `reconstruct --scene` reads.
    Synth {
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        synth: cli::SynthArgs,
    },
}

fn info() -> Result<()> {
    let (list, pick) = posefuse::bp::gpu::device::adapters();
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

/// Library messages as `posefuse: ...` lines on stderr: posefuse's own notices unless
/// `quiet`, everyone's warnings and errors (wgpu's only when they are errors). RUST_LOG, when
/// set, chooses instead.
fn init_logging(quiet: bool) {
    let mut b = env_logger::Builder::new();
    b.filter_level(log::LevelFilter::Error);
    b.filter_module("posefuse", if quiet { log::LevelFilter::Warn } else { log::LevelFilter::Info });
    if let Ok(spec) = std::env::var("RUST_LOG") {
        b.parse_filters(&spec);
    }
    b.format(|f, r| match r.level() {
        log::Level::Info | log::Level::Debug | log::Level::Trace => writeln!(f, "posefuse: {}", r.args()),
        level => writeln!(f, "posefuse: {}: {}", level.as_str().to_lowercase(), r.args()),
    });
    b.init();
}

fn run(cli: Cli) -> Result<bool> {
    match cli.command {
        Command::Reconstruct(a) => cli::reconstruct::run(a)?,
        Command::Batch(a) => return cli::batch::run(a),
        Command::Detect(a) => cli::detect::run(a)?,
        Command::Live(a) => cli::live::run(a)?,
        Command::Verify(a) => return cli::verify::run(a),
        Command::Info => info()?,
        Command::Bench(a) => cli::bench::run(a)?,
        Command::Eval(a) => cli::eval::run(a)?,
        Command::Synth { out, synth } => {
            let cfg = synth.config();
            cfg.check()?;
            let scene = posefuse::input::synth::generate(&cfg);
            posefuse::input::scene_dir::write(&out, &scene)?;
            println!("wrote {} ({} frames, {} cameras) to {}", scene.name, scene.frames, scene.cameras.len(), out.display());
        }
    }
    Ok(true)
}

fn main() -> ExitCode {
    let backtrace = std::env::var("POSEFUSE_BACKTRACE").is_ok_and(|v| v == "1");
    // SAFETY: no other thread exists yet. Mesa's device-select layer prints "XDG_RUNTIME_DIR is
    // invalid" on headless machines, and posefuse picks the adapter itself; errors capture a
    // backtrace only when it will be printed.
    unsafe {
        if std::env::var_os("NODEVICE_SELECT").is_none() {
            std::env::set_var("NODEVICE_SELECT", "1");
        }
        std::env::set_var("RUST_LIB_BACKTRACE", if backtrace { "1" } else { "0" });
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!("posefuse: error: {} (posefuse --help lists the commands and options)", cli::one_line(&cli::clap_message(&e)));
            return ExitCode::from(2);
        }
    };
    cli::QUIET.store(cli.quiet, Ordering::Relaxed);
    init_logging(cli.quiet);
    match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("posefuse: error: {}", cli::one_line(&format!("{e:#}")));
            if backtrace {
                eprintln!("{}", e.backtrace());
            }
            ExitCode::FAILURE
        }
    }
}
