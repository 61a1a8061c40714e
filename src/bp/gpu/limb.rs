//! `shaders/limb.wgsl` on the GPU (CPU twin: `src/bp/cpu/limb.rs`): one workgroup per limb
//! factor; the bones' lengths (`limb_lengths`, (L, coef) per factor) are set by the host as
//! they are estimated.

use super::{GpuEngine, Stage, read, read_write, uniform};
use crate::bp::types::limb_params;
use crate::error::{Error, Result};
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "limb",
    source: include_str!("../../../shaders/limb.wgsl"),
    bindings: &[uniform("params"), read("limb_factors"), read("limb_lengths"), read("positions"), read("beliefs"), read_write("messages")],
};

pub(super) fn record(e: &mut GpuEngine, factors: Range<usize>) {
    let p = limb_params(&e.graph, &e.params, 0..0);
    e.record_per_item(&STAGE, factors, p, usize::MAX, (1, 1));
}

pub(super) fn set_lengths(e: &mut GpuEngine, lengths: &[[f32; 2]]) -> Result<()> {
    if lengths.len() != e.graph.limb.len() {
        return Err(Error::Config(format!("{} bone lengths for {} limb factors", lengths.len(), e.graph.limb.len())));
    }
    e.write_f32("limb_lengths", lengths.as_flattened())
}
