//! CPU twin of `shaders/collision.wgsl`: messages of the pairwise left/right collision factors,
//! log f = -softplus(k (c - d)). Same phases and summation order as the shader.

use super::{MAX_M, lanes, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::{exp, ln, softplus};
use rayon::prelude::*;

#[inline(always)]
fn log_factor(right: [f32; 3], left: [f32; 3], sharpness: f32, centre: f32) -> f32 {
    let dx = right[0] - left[0];
    let dy = right[1] - left[1];
    let dz = right[2] - left[2];
    let d = (dx * dx + dy * dy + dz * dz).sqrt();
    -softplus(sharpness * (centre - d))
}

fn factor(params: &BpParams, vars: [u32; 2], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32]) {
    let m = params.m as usize;
    let mut pos = [[[0.0f32; 3]; MAX_M]; 2];
    let mut mu = [[0.0f32; MAX_M]; 2];
    // Relative to the right joint's first hypothesis, as in temporal.rs.
    let o = positions[vars[0] as usize * m];
    for r in 0..2 {
        let v = vars[r] as usize;
        for k in 0..m {
            let p = positions[v * m + k];
            pos[r][k] = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
            mu[r][k] = beliefs[v * m + k] - out[r * m + k];
        }
        // Shifted to a maximum of 0, as in temporal.rs.
        let top = super::temporal::max_of(&mu[r][..m]);
        for k in 0..m {
            mu[r][k] -= top;
        }
    }
    // The log factor of every (right, left) pair, once for both messages (the shader computes
    // it in each: the same operations, so the same values).
    let mut lf = vec![0.0f32; m * m];
    for a in 0..m {
        for b in 0..m {
            lf[a * m + b] = log_factor(pos[0][a], pos[1][b], params.coef, params.centre);
        }
    }
    let mut raw = [[0.0f32; MAX_M]; 2];
    let mut xs = [0.0f32; MAX_M];
    for r in 0..2 {
        let o = 1 - r;
        for a in 0..m {
            let mut mx = f32::NEG_INFINITY;
            for b in 0..m {
                let f = if r == 0 { lf[a * m + b] } else { lf[b * m + a] };
                xs[b] = f + mu[o][b];
                mx = mx.max(xs[b]);
            }
            let mut acc = [0.0f32; 8];
            for chunk in xs[..m].chunks_exact(8) {
                for k in 0..8 {
                    acc[k] += exp(chunk[k] - mx);
                }
            }
            raw[r][a] = mx + ln(lanes(acc));
        }
    }
    for r in 0..2 {
        write_message(&raw[r][..m], &mut out[r * m..(r + 1) * m], params.damping);
    }
}

/// Bindings in `@binding` order: params, factors, positions, beliefs, messages.
pub fn collision(params: &BpParams, factors: &[[u32; 2]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 2 * start) * m..(base + 2 * (start + count)) * m];
    slots.par_chunks_mut(2 * m).enumerate().for_each(|(i, out)| factor(params, factors[start + i], positions, beliefs, out));
}
