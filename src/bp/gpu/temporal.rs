//! `shaders/temporal.wgsl` on the GPU (CPU twin: `src/bp/cpu/temporal.rs`): the loopy ternary
//! messages of the flooding schedule, one workgroup per factor. Its inner sums live in
//! `temporal_scratch`, 6 M^2 floats per workgroup, made on the kernel's first use (only the
//! flooding schedule runs it) for at most `SCRATCH_BYTES`: fewer factors per dispatch beyond.

use super::{GpuEngine, Stage, read, read_write, uniform, zeroed};
use crate::bp::types::{BpParams, temporal_params};
use crate::error::Result;
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "temporal",
    source: include_str!("../../../shaders/temporal.wgsl"),
    bindings: &[uniform("params"), read("temporal_factors"), read("positions"), read("beliefs"), read_write("messages"), read_write("temporal_scratch")],
};

const SCRATCH_BYTES: u64 = 64 << 20;

pub(super) fn record(e: &mut GpuEngine, factors: Range<usize>) -> Result<()> {
    let stride = 6 * e.graph.m * e.graph.m;
    if !e.buffers.contains_key("temporal_scratch") {
        let region_bytes = (stride * 4) as u64;
        let fit = (SCRATCH_BYTES.min(e.gpu.limits.max_storage_buffer_binding_size) / region_bytes).max(1) as usize;
        e.temporal_per_dispatch = fit.min(e.limits.max_workgroups as usize).min(e.graph.temporal.len()).max(1);
        let bytes = e.temporal_per_dispatch as u64 * region_bytes;
        let gpu = &e.gpu;
        let scratch = gpu.scoped("allocating GPU buffers", || zeroed(gpu, "temporal scratch", bytes))??;
        e.insert("temporal_scratch", scratch);
    }
    let base = BpParams { scratch_stride: stride as u32, ..temporal_params(&e.graph, &e.params, 0..0) };
    e.record_per_item(&STAGE, factors, base, e.temporal_per_dispatch, (1, 1));
    Ok(())
}
