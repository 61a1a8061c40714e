//! `shaders/belief.wgsl` (CPU twin: `src/bp/cpu/belief.rs`). Bindings, in order: params, incoming, unary, messages, beliefs.
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/belief.wgsl");
