//! `shaders/collision.wgsl` on the GPU (CPU twin: `src/bp/cpu/collision.rs`): one workgroup
//! per left/right collision factor.

use super::{GpuEngine, Stage, read, read_write, uniform};
use crate::bp::types::collision_params;
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "collision",
    source: include_str!("../../../shaders/collision.wgsl"),
    bindings: &[uniform("params"), read("collision_factors"), read("positions"), read("beliefs"), read_write("messages")],
};

pub(super) fn record(e: &mut GpuEngine, factors: Range<usize>) {
    let p = collision_params(&e.graph, &e.params, 0..0);
    e.record_per_item(&STAGE, factors, p, usize::MAX, (1, 1));
}
