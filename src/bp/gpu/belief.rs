//! `shaders/belief.wgsl` on the GPU (CPU twin: `src/bp/cpu/belief.rs`): one invocation per
//! variable.

use super::{GpuEngine, Stage, read, read_write, uniform};
use crate::bp::types::var_params;
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "belief",
    source: include_str!("../../../shaders/belief.wgsl"),
    bindings: &[uniform("params"), read("incoming"), read("unary"), read("messages"), read_write("beliefs")],
};

pub(super) fn record(e: &mut GpuEngine, vars: Range<usize>) {
    let p = var_params(&e.graph, 0..0);
    e.record_per_var(&STAGE, vars, p);
}
