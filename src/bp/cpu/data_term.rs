//! CPU twin of `shaders/data_term.wgsl`: project every hypothesis into the heat map of every
//! camera that saw the joint (`Problem::joint_cams`), sample bilinearly, average, floor, take
//! the log. A joint no camera saw has the floor for every hypothesis.

use crate::bp::types::{DataParams, MapInfo};
use crate::model::camera::GpuCamera;
use crate::fastmath::ln;
use crate::model::heatmap::bilinear;
use rayon::prelude::*;

/// Bindings in `@binding` order: params, cameras, maps, pf_frames, joint_cams, positions, heat,
/// unary.
#[allow(clippy::too_many_arguments)]
pub fn data_term(params: &DataParams, cameras: &[GpuCamera], maps: &[MapInfo], pf_frames: &[u32], joint_cams: &[u32], positions: &[[f32; 4]], heat: &[f32], unary: &mut [f32]) {
    let m = params.m as usize;
    let j_n = params.joints as usize;
    let (start, count) = (params.var_start as usize, params.var_count as usize);
    unary[start * m..(start + count) * m].par_chunks_mut(m).enumerate().for_each(|(i, out)| {
        let v = start + i;
        let mask = joint_cams[v];
        let j = (v % j_n) as u32;
        let frame_base = (pf_frames[v / j_n] - params.chunk_first_frame) as usize * params.frame_stride as usize;
        for (k, o) in out.iter_mut().enumerate() {
            let p = positions[v * m + k];
            let mut sum = 0.0f32;
            for c in 0..params.cameras as usize {
                if mask & (1 << c) == 0 {
                    continue;
                }
                let Some([u, w]) = cameras[c].project([p[0], p[1], p[2]]) else { continue };
                let mi = maps[c];
                let base = frame_base + (mi.offset + j * mi.cells) as usize;
                sum += bilinear(&heat[base..base + mi.cells as usize], mi.width, mi.height, mi.inv_scale, u, w);
            }
            let n = mask.count_ones();
            let mean = if n == 0 { 0.0 } else { sum / n as f32 };
            *o = ln(mean.max(params.floor));
        }
    });
}
