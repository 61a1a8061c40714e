//! `shaders/chain.wgsl` on the GPU (CPU twin: `src/bp/cpu/chain.rs`): the temporal chains in
//! blocks (`crf::Blocks`), one workgroup per block. Its buffers: the block table (the blocks,
//! then their variables), the separator messages ([parity][block][direction] M^2 each), and
//! `chain_scratch`, one region per workgroup of a dispatch (alpha, beta and phi of a block),
//! allocated for at most `SCRATCH_BYTES` (fewer blocks per dispatch beyond).

use super::{GpuEngine, Stage, read, read_write, storage, uniform, zeroed};
use crate::bp::engine::Problem;
use crate::bp::types::{BpParams, WG, chain_params};
use crate::crf::Side;
use crate::error::{Error, Result};

pub const STAGE: Stage = Stage {
    name: "chain",
    source: include_str!("../../../shaders/chain.wgsl"),
    bindings: &[
        uniform("params"),
        read("block_table"),
        read("positions"),
        read("unary"),
        read("incoming"),
        read_write("messages"),
        read_write("separators"),
        read_write("chain_scratch"),
    ],
};

const SCRATCH_BYTES: u64 = 256 << 20;

/// Loop iterations lavapipe allows one shader invocation, all its loops together (Mesa's
/// LP_MAX_TGSI_LOOP_ITERATIONS): past them every loop runs once and stops, without an error.
/// The kernels keep each dispatch's invocations under half of it (docs/DESIGN.md).
const LAVAPIPE_LOOP_LIMIT: usize = 65535;

/// Chain steps (`chain.wgsl`: chain_step) per dispatch for blocks of at most `vars` variables
/// of `m` states: an invocation's loop iterations in one step are at most those of its share
/// of the M^2 entries (two log-sum-exp passes of m / 8 iterations, the shift), of the phi
/// rows (m per message slot, and two passes: (MAX_FACTORS_PER_VAR + 2) m per variable), one
/// message (8 m) and a workgroup maximum.
pub fn chain_steps_per_dispatch(m: usize, vars: usize) -> usize {
    let wg = WG as usize;
    let phi = vars.div_ceil(wg) * (crate::crf::MAX_FACTORS_PER_VAR + 2) * m;
    let per_step = (m * m).div_ceil(wg) * (m / 4 + 2) + phi + 8 * m + 4 * wg;
    (LAVAPIPE_LOOP_LIMIT / 2 / per_step).max(1)
}

pub(super) fn prepare(e: &mut GpuEngine, p: &Problem) -> Result<()> {
    e.blocks = p.graph.temporal_blocks(p.params.block_factors());
    let (blocks, m) = (&e.blocks, p.graph.m);
    let mm = m * m;
    let table = blocks.table();
    e.chain_stride = (blocks.max_vars + 1) * mm + blocks.max_vars * m;
    let region_bytes = (e.chain_stride * 4) as u64;
    let binding = e.gpu.limits.max_storage_buffer_binding_size;
    if !blocks.blocks.is_empty() && region_bytes > binding {
        return Err(Error::Gpu(format!(
            "a temporal block of {} frames needs {} MiB of GPU scratch but {} binds at most {} MiB per buffer; use --schedule parallel, a shorter --window, or fewer --hypotheses",
            blocks.max_vars,
            region_bytes >> 20,
            e.gpu.info.name,
            binding >> 20
        )));
    }
    let fit = (SCRATCH_BYTES.min(binding) / region_bytes.max(1)).max(1) as usize;
    e.chain_per_dispatch = fit.min(e.limits.max_workgroups as usize).min(blocks.blocks.len()).max(1);
    let (scratch_bytes, sep_bytes) = (e.chain_per_dispatch as u64 * region_bytes, (4 * blocks.blocks.len() * mm * 4) as u64);
    let gpu = &e.gpu;
    let made = gpu.scoped("allocating GPU buffers", || -> Result<_> {
        Ok((storage(gpu, "temporal-block", bytemuck::cast_slice(&table))?, zeroed(gpu, "separator", sep_bytes)?, zeroed(gpu, "chain scratch", scratch_bytes)?))
    })??;
    e.insert("block_table", made.0);
    e.insert("separators", made.1);
    e.insert("chain_scratch", made.2);
    Ok(())
}

/// Separators back to 0 (no message yet), with the messages' reset.
pub(super) fn reset(e: &mut GpuEngine) -> Result<()> {
    let seps = 4 * e.blocks.blocks.len() * e.graph.m * e.graph.m;
    e.write_f32("separators", &vec![0.0f32; seps])
}

pub(super) fn record(e: &mut GpuEngine, side: Side, parity: u32) {
    let blocks = e.blocks.side(side);
    let base = BpParams { scratch_stride: e.chain_stride as u32, ..chain_params(&e.graph, &e.params, &e.blocks, 0..0, parity) };
    let steps = (2 * e.blocks.max_vars).saturating_sub(1);
    let per = chain_steps_per_dispatch(e.graph.m, e.blocks.max_vars);
    e.record_per_item(&STAGE, blocks, base, e.chain_per_dispatch, (steps, per));
}
