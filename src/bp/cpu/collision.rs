//! CPU twin of `shaders/collision.wgsl`: messages of the pairwise left/right collision factors,
//! log f = -softplus(k (c - d)). Same phases and summation order as the shader.

use super::simd::{F8, Kernel, Plain, dispatch, lse_columns, lse_row};
use super::{MAX_M, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::ln;
use rayon::prelude::*;

/// log f = -softplus(sharpness (centre - d)) of 8 pairs, `fastmath::softplus`'s operations.
#[inline(always)]
fn log_factor<V: F8>(right: [V; 3], left: [V; 3], sharpness: V, centre: V) -> V {
    let d: [V; 3] = std::array::from_fn(|i| right[i].sub(left[i]));
    let d = d[0].mul(d[0]).add(d[1].mul(d[1])).add(d[2].mul(d[2])).sqrt();
    let x = sharpness.mul(centre.sub(d));
    x.max(V::splat(0.0)).add(V::splat(1.0).add(x.abs().neg().exp()).ln()).neg()
}

/// One factor's two messages, for `simd::dispatch`.
struct Factor<'a> {
    params: &'a BpParams,
    vars: [u32; 2],
    positions: &'a [[f32; 4]],
    beliefs: &'a [f32],
    out: &'a mut [f32],
    /// The log factor of every (right, left) pair, [right][left].
    table: &'a mut Vec<f32>,
}

impl Kernel for Factor<'_> {
    type Out = ();
    #[inline(always)]
    fn run<V: F8>(self) {
        let (params, vars, out) = (self.params, self.vars, self.out);
        let m = params.m as usize;
        let mut pos = [[[0.0f32; MAX_M]; 3]; 2];
        let mut mu = [[0.0f32; MAX_M]; 2];
        // Relative to the right joint's first hypothesis, as in temporal.rs.
        let o = self.positions[vars[0] as usize * m];
        for r in 0..2 {
            let v = vars[r] as usize;
            for k in 0..m {
                let p = self.positions[v * m + k];
                for i in 0..3 {
                    pos[r][i][k] = p[i] - o[i];
                }
                mu[r][k] = self.beliefs[v * m + k] - out[r * m + k];
            }
            // Shifted to a maximum of 0, as in temporal.rs.
            let top = super::temporal::max_of(&mu[r][..m]);
            for k in 0..m {
                mu[r][k] -= top;
            }
        }
        // The log factor of every pair, once for both messages (the shader computes it in
        // each: the same operations, so the same values).
        let (sharpness, centre) = (V::splat(params.coef), V::splat(params.centre));
        let lf = &mut *self.table;
        lf.resize(m * m, 0.0);
        for a in 0..m {
            let right = std::array::from_fn(|i| V::splat(pos[0][i][a]));
            for b in (0..m).step_by(8) {
                let left = std::array::from_fn(|i| V::load(&pos[1][i][b..]));
                log_factor(right, left, sharpness, centre).store(&mut lf[a * m + b..]);
            }
        }
        // Message to right a: over left b of lf[a][b] + mu_left[b], lanes b mod 8; to left b:
        // over right a of lf[a][b] + mu_right[a], 8 outputs b at once.
        let mut raw = [[0.0f32; MAX_M]; 2];
        for a in 0..m {
            let (mx, sum) = lse_row::<V, Plain>(m, f32::NEG_INFINITY, |b| V::load(&lf[a * m + b..]).add(V::load(&mu[1][b..])));
            raw[0][a] = mx + ln(sum);
        }
        for b in (0..m).step_by(8) {
            let (mx, sum) = lse_columns::<V, Plain>(m, f32::NEG_INFINITY, |r| V::load(&lf[r * m + b..]).add(V::splat(mu[0][r])));
            mx.add(sum.ln()).store(&mut raw[1][b..]);
        }
        for r in 0..2 {
            write_message(&raw[r][..m], &mut out[r * m..(r + 1) * m], params.damping);
        }
    }
}

/// Bindings in `@binding` order: params, collision_factors, positions, beliefs, messages.
pub fn collision(params: &BpParams, collision_factors: &[[u32; 2]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 2 * start) * m..(base + 2 * (start + count)) * m];
    slots.par_chunks_mut(2 * m).enumerate().for_each_init(Vec::new, |table, (i, out)| {
        dispatch(Factor { params, vars: collision_factors[start + i], positions, beliefs, out, table })
    });
}
