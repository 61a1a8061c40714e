//! CPU twin of `shaders/argmax.wgsl`: the most likely hypothesis of each variable (ties to the
//! lowest index), and the estimate around it: the belief-weighted mean of the hypotheses within
//! `mean_radius2` of it (their posterior mean there, one mean-shift step from the mode) and the
//! belief mass within `radius2` (the confidence).
//!
//! Why the mean: the hypotheses are samples of the heat maps, so the single most likely one
//! carries its sampling noise (several pixels) into the 3D track; the local mean averages it
//! out without pulling towards a second mode (a left/right ghost) farther than the radius.

use crate::bp::types::BpParams;
use crate::fastmath::{exp, recip};
use rayon::prelude::*;

/// Bindings in `@binding` order: params, positions, beliefs, chosen, estimate.
/// `estimate[v]` = (x, y, z of the local mean, confidence).
pub fn argmax(params: &BpParams, positions: &[[f32; 4]], beliefs: &[f32], chosen: &mut [u32], estimate: &mut [[f32; 4]]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    chosen[start..start + count].par_iter_mut().zip(estimate[start..start + count].par_iter_mut()).enumerate().for_each(|(i, (ch, est))| {
        let v = start + i;
        let b = &beliefs[v * m..(v + 1) * m];
        let mut best = 0usize;
        for k in 1..m {
            if b[k] > b[best] {
                best = k;
            }
        }
        let p = positions[v * m + best];
        // Offsets from the chosen point keep the sums small and their rounding the same on
        // both engines.
        let (mut conf, mut mass, mut sx, mut sy, mut sz) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for k in 0..m {
            let q = positions[v * m + k];
            let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
            let d2 = dx * dx + dy * dy + dz * dz;
            if d2 <= params.mean_radius2 {
                let w = exp(b[k]);
                mass += w;
                sx += w * dx;
                sy += w * dy;
                sz += w * dz;
                if d2 <= params.radius2 {
                    conf += w;
                }
            }
        }
        *ch = best as u32;
        // mass > 0: the chosen hypothesis itself is inside, with the largest belief.
        let r = recip(mass);
        *est = [p[0] + sx * r, p[1] + sy * r, p[2] + sz * r, conf];
    });
}
