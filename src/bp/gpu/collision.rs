//! `shaders/collision.wgsl` (CPU twin: `src/bp/cpu/collision.rs`). Bindings, in order: params, factors, positions, beliefs, messages.
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/collision.wgsl");
