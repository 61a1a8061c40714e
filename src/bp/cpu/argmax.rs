//! CPU twin of `shaders/argmax.wgsl`: the most likely hypothesis of each variable (ties to the
//! lowest index) and the belief mass within a radius of it.

use crate::bp::types::BpParams;
use crate::fastmath::exp;
use rayon::prelude::*;

/// Bindings in `@binding` order: params, positions, beliefs, chosen, confidence.
pub fn argmax(params: &BpParams, positions: &[[f32; 4]], beliefs: &[f32], chosen: &mut [u32], confidence: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    chosen[start..start + count].par_iter_mut().zip(confidence[start..start + count].par_iter_mut()).enumerate().for_each(|(i, (ch, conf))| {
        let v = start + i;
        let b = &beliefs[v * m..(v + 1) * m];
        let mut best = 0usize;
        for k in 1..m {
            if b[k] > b[best] {
                best = k;
            }
        }
        let p = positions[v * m + best];
        let mut mass = 0.0f32;
        for k in 0..m {
            let q = positions[v * m + k];
            let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
            if dx * dx + dy * dy + dz * dz <= params.radius2 {
                mass += exp(b[k]);
            }
        }
        *ch = best as u32;
        *conf = mass;
    });
}
