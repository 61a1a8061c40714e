//! Belief propagation: the one host schedule (`schedule`), the engine trait it drives
//! (`engine`), what the engines share with the WGSL kernels (`types`), and the two engines:
//! `cpu` (the reference, one file per shader) and `gpu` (wgpu, one file per shader);
//! `stage_timer` times each stage of either.

pub mod cpu;
pub mod engine;
pub mod gpu;
pub mod schedule;
pub mod stage_timer;
pub mod types;

pub use engine::Engine;

/// Which engine runs the data term and BP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The GPU engine on a hardware adapter, else the CPU engine (saying why).
    Auto,
    /// The GPU engine on whatever adapter the environment picks, software ones included.
    Gpu,
    Cpu,
}

/// The engine `backend` names. Auto takes the GPU engine only on a hardware adapter: a
/// software one (lavapipe, llvmpipe, WARP) is CPU code slower than the CPU engine. The adapter
/// is looked at before it is opened: opening lavapipe compiles every kernel through LLVM, 0.3-1.0
/// s of a run on the 2-core VM for an engine then dropped.
pub fn open_engine(backend: Backend) -> crate::Result<Box<dyn Engine>> {
    let software = |name: &str| {
        log::info!("using the CPU engine: the only GPU adapter is a software one ({name}); --backend gpu uses it anyway");
        Box::new(cpu::CpuEngine::new())
    };
    Ok(match backend {
        Backend::Cpu => Box::new(cpu::CpuEngine::new()),
        Backend::Gpu => Box::new(gpu::GpuEngine::new()?),
        Backend::Auto => {
            let (list, pick) = gpu::device::adapters();
            match pick.map(|i| &list[i]) {
                Some(adapter) if adapter.software => software(&adapter.name),
                _ => match gpu::GpuEngine::new() {
                    Ok(e) if !e.is_software() => Box::new(e),
                    Ok(e) => software(e.adapter_name()),
                    Err(e) => {
                        log::info!("using the CPU engine: {e}");
                        Box::new(cpu::CpuEngine::new())
                    }
                },
            }
        }
    })
}
