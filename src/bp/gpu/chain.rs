//! `shaders/chain.wgsl` (CPU twin: `src/bp/cpu/chain.rs`). Bindings, in order: params, the block
//! table, positions, unary, incoming, messages, separators, scratch.
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/chain.wgsl");
