//! CPU twin of `shaders/data_term.wgsl`: project every hypothesis into the heat map of every
//! camera that sees the person, sample bilinearly, average, floor, take the log.

use crate::bp::types::{DataParams, MapInfo, PfInfo};
use crate::camera::GpuCamera;
use crate::fastmath::ln;
use crate::heatmap::bilinear;
use rayon::prelude::*;

/// Bindings in `@binding` order: params, cameras, maps, pfs (person-frames), positions, heat, unary.
pub fn data_term(params: &DataParams, cameras: &[GpuCamera], maps: &[MapInfo], pfs: &[PfInfo], positions: &[[f32; 4]], heat: &[f32], unary: &mut [f32]) {
    let m = params.m as usize;
    let j_n = params.joints as usize;
    let (start, count) = (params.var_start as usize, params.var_count as usize);
    unary[start * m..(start + count) * m].par_chunks_mut(m).enumerate().for_each(|(i, out)| {
        let v = start + i;
        let pf = pfs[v / j_n];
        let j = (v % j_n) as u32;
        let frame_base = (pf.frame - params.chunk_first_frame) as usize * params.frame_stride as usize;
        for (k, o) in out.iter_mut().enumerate() {
            let p = positions[v * m + k];
            let mut sum = 0.0f32;
            for c in 0..params.cameras as usize {
                if pf.cam_mask & (1 << c) == 0 {
                    continue;
                }
                let Some([u, w]) = cameras[c].project([p[0], p[1], p[2]]) else { continue };
                let mi = maps[c];
                let base = frame_base + (mi.offset + j * mi.cells) as usize;
                sum += bilinear(&heat[base..base + mi.cells as usize], mi.width, mi.height, mi.inv_scale, u, w);
            }
            let mean = sum / pf.n_cams as f32;
            *o = ln(mean.max(params.floor));
        }
    });
}
