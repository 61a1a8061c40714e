//! `shaders/temporal.wgsl` (CPU twin: `src/bp/cpu/temporal.rs`). Bindings, in order: params, factors, positions, beliefs, messages, scratch
//! (the inner sums; the CPU twin keeps them in its own memory).
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/temporal.wgsl");
