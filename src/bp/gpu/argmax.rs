//! `shaders/argmax.wgsl` on the GPU (CPU twin: `src/bp/cpu/argmax.rs`): one invocation per
//! variable; its outputs start as u32::MAX and NaN, so that one the kernel never wrote cannot
//! pass a comparison.

use super::{GpuEngine, Stage, read, read_write, storage, uniform};
use crate::bp::types::var_params;
use crate::error::Result;

pub const STAGE: Stage = Stage {
    name: "argmax",
    source: include_str!("../../../shaders/argmax.wgsl"),
    bindings: &[uniform("params"), read("positions"), read("beliefs"), read_write("chosen"), read_write("estimate")],
};

pub(super) fn prepare(e: &mut GpuEngine) -> Result<()> {
    let n = e.graph.num_vars;
    let gpu = &e.gpu;
    let (chosen, estimate) = gpu.scoped("allocating GPU buffers", || -> Result<_> {
        Ok((storage(gpu, "argmax", bytemuck::cast_slice(&vec![u32::MAX; n]))?, storage(gpu, "estimate", bytemuck::cast_slice(&vec![f32::NAN; 4 * n]))?))
    })??;
    e.insert("chosen", chosen);
    e.insert("estimate", estimate);
    Ok(())
}

/// The chosen hypothesis and the estimate of every variable.
pub(super) fn run(e: &mut GpuEngine) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
    let n = e.graph.num_vars;
    let p = var_params(&e.graph, 0..0);
    e.record_per_var(&STAGE, 0..n, p);
    let chosen: Vec<u32> = e.read("chosen", n)?;
    let estimate = e.read_f32("estimate", 4 * n)?.chunks_exact(4).map(|x| [x[0], x[1], x[2], x[3]]).collect();
    Ok((chosen, estimate))
}
