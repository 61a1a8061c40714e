//! `shaders/data_term.wgsl` on the GPU (CPU twin: `src/bp/cpu/data_term.rs`): one invocation
//! per hypothesis. The heat maps of a chunk are uploaded in parts of at most the adapter's
//! binding limit (`ChunkLimits::max_heat_bytes`), each run before the next is uploaded.

use super::{GpuEngine, Stage, WG, read, read_write, storage, uniform};
use crate::bp::types::DataParams;
use crate::error::{Error, Result};
use std::ops::Range;

pub const STAGE: Stage = Stage {
    name: "data_term",
    source: include_str!("../../../shaders/data_term.wgsl"),
    bindings: &[uniform("params"), read("cameras"), read("maps"), read("pf_frames"), read("joint_cams"), read("positions"), read("heat"), read_write("unary")],
};

pub(super) fn run(e: &mut GpuEngine, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()> {
    let frames = heat.len() / frame_stride.max(1);
    if frame_stride as u64 * 4 > e.limits.max_heat_bytes {
        return Err(Error::Gpu(format!("one frame of heat maps ({} MiB) exceeds the adapter's binding limit", (frame_stride * 4) >> 20)));
    }
    let per_upload = ((e.limits.max_heat_bytes / (frame_stride as u64 * 4).max(1)) as usize).max(1);
    let m = e.graph.m;
    let mut f0 = 0;
    while f0 < frames {
        let f1 = (f0 + per_upload).min(frames);
        let (a, b) = (e.graph.frame_vars[chunk_first_frame + f0], e.graph.frame_vars[chunk_first_frame + f1]);
        let sub = a.max(vars.start)..b.min(vars.end);
        if !sub.is_empty() {
            e.flush()?;
            let buf = storage(&e.gpu, "heat-map", bytemuck::cast_slice(&heat[f0 * frame_stride..f1 * frame_stride]))?;
            e.insert("heat", buf);
            let step = (e.limits.max_workgroups as usize * WG as usize / m).max(1);
            let mut s = sub.start;
            while s < sub.end {
                let n = step.min(sub.end - s);
                let p = DataParams {
                    var_start: s as u32,
                    var_count: n as u32,
                    m: m as u32,
                    joints: crate::model::body::NUM_JOINTS as u32,
                    chunk_first_frame: (chunk_first_frame + f0) as u32,
                    frame_stride: frame_stride as u32,
                    floor: e.params.data_floor,
                    cameras: e.n_cameras,
                };
                e.record(&STAGE, bytemuck::bytes_of(&p), ((n * m) as u32).div_ceil(WG));
                s += n;
            }
            e.flush()?;
        }
        f0 = f1;
    }
    Ok(())
}
