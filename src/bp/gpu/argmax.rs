//! `shaders/argmax.wgsl` (CPU twin: `src/bp/cpu/argmax.rs`). Bindings, in order: params, positions, beliefs, chosen, confidence.
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/argmax.wgsl");
