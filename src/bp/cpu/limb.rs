//! CPU twin of `shaders/limb.wgsl`: messages of the limb factors, log f = -min(coef (d - L)^2,
//! cap), d the distance between the bone's two joints, L the person's length of the bone and
//! coef = 1 / (2 sigma^2), both per factor (`limb_lengths`), the cap in `params.coef`
//! (`CrfParams::limb_cap_nats`). The same phases and summation order as the shader, and as the
//! collision kernel: both run `pairwise::messages` with their own log factor.

use super::pairwise::{self, Pair};
use super::simd::{F8, Kernel, dispatch};
use crate::bp::types::BpParams;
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
    pair: Pair<'a>,
    /// (L, coef).
    length: [f32; 2],
}

impl Kernel for Factor<'_> {
    type Out = ();
    #[inline(always)]
    fn run<V: F8>(self) {
        let (length, coef, cap) = (V::splat(self.length[0]), V::splat(self.length[1]), V::splat(self.pair.params.coef));
        pairwise::messages::<V>(self.pair, |a, b| log_factor(a, b, length, coef, cap));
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
        dispatch(Factor { pair: Pair { params, vars: limb_factors[f], positions, beliefs, out, table }, length: limb_lengths[f] })
    });
}
