//! `shaders/data_term.wgsl` (CPU twin: `src/bp/cpu/data_term.rs`). Bindings, in order: params, cameras, maps, person-frames, positions, heat maps, unary.
//! The engine (`mod.rs`) records its dispatches and binds those buffers.

pub const SOURCE: &str = include_str!("../../../shaders/data_term.wgsl");
