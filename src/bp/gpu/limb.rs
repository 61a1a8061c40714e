//! `shaders/limb.wgsl` on the GPU (CPU twin: `src/bp/cpu/limb.rs`): one workgroup per limb
//! factor; the bones' shapes (`limb_bones`, `types::LimbBone` per factor) are set by the host
//! as their lengths are estimated.

use super::{GpuEngine, Stage, read, read_write, uniform};
use crate::bp::types::{LimbBone, limb_params};
use crate::error::{Error, Result};
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "limb",
    source: include_str!("../../../shaders/limb.wgsl"),
    bindings: &[uniform("params"), read("limb_factors"), read("limb_bones"), read("positions"), read("beliefs"), read_write("messages")],
};

pub(super) fn record(e: &mut GpuEngine, factors: Range<usize>) {
    let p = limb_params(&e.graph, &e.params, 0..0);
    e.record_per_item(&STAGE, factors, p, usize::MAX, (1, 1));
}

pub(super) fn set_bones(e: &mut GpuEngine, bones: &[LimbBone]) -> Result<()> {
    if bones.len() != e.graph.limb.len() {
        return Err(Error::Config(format!("{} bone shapes for {} limb factors", bones.len(), e.graph.limb.len())));
    }
    e.write_f32("limb_bones", bytemuck::cast_slice(bones))
}
