//! CPU twin of `shaders/limb.wgsl`: messages of the limb factors, log f = -min(coef (d - L)^2,
//! cap), d the distance between the bone's two joints, L the person's length of the bone and
//! coef = 1 / (2 sigma^2), both per factor (`limb_lengths`), the cap in `params.coef`
//! (`CrfParams::limb_cap_nats`). The same phases and summation order as the shader, and as the
//! collision kernel, whose pairwise form it shares.

use super::simd::{F8, Kernel, Plain, dispatch, lse_columns, lse_row};
use super::{MAX_M, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::ln;
use rayon::prelude::*;

/// log f = -min(coef (d - L)^2, cap) of 8 pairs.
#[inline(always)]
fn log_factor<V: F8>(a: [V; 3], b: [V; 3], length: V, coef: V, cap: V) -> V {
    let d: [V; 3] = std::array::from_fn(|i| a[i].sub(b[i]));
    let e = d[0].mul(d[0]).add(d[1].mul(d[1])).add(d[2].mul(d[2])).sqrt().sub(length);
    coef.mul(e.mul(e)).min(cap).neg()
}

/// One factor's two messages, for `simd::dispatch`.
struct Factor<'a> {
    params: &'a BpParams,
    vars: [u32; 2],
    /// (L, coef).
    length: [f32; 2],
    positions: &'a [[f32; 4]],
    beliefs: &'a [f32],
    out: &'a mut [f32],
    /// The log factor of every (a, b) pair, [a][b].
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
        // Relative to the first joint's first hypothesis, as in collision.rs.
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
            let top = super::temporal::max_of(&mu[r][..m]);
            for k in 0..m {
                mu[r][k] -= top;
            }
        }
        let (length, coef, cap) = (V::splat(self.length[0]), V::splat(self.length[1]), V::splat(params.coef));
        let lf = &mut *self.table;
        lf.resize(m * m, 0.0);
        for a in 0..m {
            let pa = std::array::from_fn(|i| V::splat(pos[0][i][a]));
            for b in (0..m).step_by(8) {
                let pb = std::array::from_fn(|i| V::load(&pos[1][i][b..]));
                log_factor(pa, pb, length, coef, cap).store(&mut lf[a * m + b..]);
            }
        }
        // To a: over b of lf[a][b] + mu_b[b], lanes b mod 8; to b: over a of lf[a][b] + mu_a[a].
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

/// Bindings in `@binding` order: params, limb_factors, limb_lengths, positions, beliefs,
/// messages.
pub fn limb(params: &BpParams, limb_factors: &[[u32; 2]], limb_lengths: &[[f32; 2]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 2 * start) * m..(base + 2 * (start + count)) * m];
    slots.par_chunks_mut(2 * m).enumerate().for_each_init(Vec::new, |table, (i, out)| {
        let f = start + i;
        dispatch(Factor { params, vars: limb_factors[f], length: limb_lengths[f], positions, beliefs, out, table })
    });
}
