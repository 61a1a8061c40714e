//! CPU twin of `shaders/collision.wgsl`: messages of the pairwise left/right collision factors,
//! log f = -softplus(k (c - d)). Same phases and summation order as the shader.

use super::pairwise::{self, Pair};
use super::simd::{F8, Kernel, dispatch};
use crate::bp::types::BpParams;
use rayon::prelude::*;

/// log f = -softplus(sharpness (centre - d)) of 8 pairs, `fastmath::softplus`'s operations.
#[inline(always)]
fn log_factor<V: F8>(right: [V; 3], left: [V; 3], sharpness: V, centre: V) -> V {
    let d: [V; 3] = std::array::from_fn(|i| right[i].sub(left[i]));
    let d = d[0].mul(d[0]).add(d[1].mul(d[1])).add(d[2].mul(d[2])).sqrt();
    let x = sharpness.mul(centre.sub(d));
    x.max(V::splat(0.0)).add(V::splat(1.0).add(x.abs().neg().exp()).ln()).neg()
}

/// One factor's two messages, for `simd::dispatch`; the first variable the right joint.
struct Factor<'a>(Pair<'a>);

impl Kernel for Factor<'_> {
    type Out = ();
    #[inline(always)]
    fn run<V: F8>(self) {
        let (sharpness, centre) = (V::splat(self.0.params.coef), V::splat(self.0.params.centre));
        pairwise::messages::<V>(self.0, |right, left| log_factor(right, left, sharpness, centre));
    }
}

/// Bindings in `@binding` order: params, collision_factors, positions, beliefs, messages.
pub fn collision(params: &BpParams, collision_factors: &[[u32; 2]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 2 * start) * m..(base + 2 * (start + count)) * m];
    slots.par_chunks_mut(2 * m).enumerate().for_each_init(Vec::new, |table, (i, out)| {
        dispatch(Factor(Pair { params, vars: collision_factors[start + i], positions, beliefs, out, table }))
    });
}
