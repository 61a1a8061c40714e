//! Belief propagation: the one host schedule (`schedule`), the engine trait it drives
//! (`engine`), the layouts shared with the WGSL kernels (`types`), and the two engines:
//! `cpu` (the reference, one file per shader) and `gpu` (wgpu, one file per shader);
//! `stage_timer` times each stage of either.

pub mod cpu;
pub mod engine;
pub mod gpu;
pub mod schedule;
pub mod stage_timer;
pub mod types;

pub use engine::Engine;
