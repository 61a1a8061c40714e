//! CPU twin of `shaders/limb.wgsl`: messages of the limb factors, log f = -min(coef (d - L)^2 +
//! rise^2, cap), d the distance between the bone's two joints, L the person's length of the bone,
//! coef = 1 / (2 sigma^2), the rise term (an ankle kept below its knee) and the cap per factor
//! (`types::LimbBone`). The same phases and summation order as the shader, and as the
//! collision kernel: both run `pairwise::messages` with their own log factor.

use super::pairwise::{self, Pair};
use super::simd::{F8, Kernel, dispatch};
use crate::bp::types::{BpParams, LimbBone};
use rayon::prelude::*;

/// A factor's `LimbBone`, in lanes: splat once per factor, not per 8 pairs.
struct Shape<V> {
    length: V,
    coef: V,
    rise_margin: V,
    rise: [V; 3],
    cap: V,
}

/// log f of 8 pairs (`LimbBone`); a = the first joint's hypothesis, b the second's.
#[inline(always)]
fn log_factor<V: F8>(a: [V; 3], b: [V; 3], s: &Shape<V>) -> V {
    let d: [V; 3] = std::array::from_fn(|i| a[i].sub(b[i]));
    let e = d[0].mul(d[0]).add(d[1].mul(d[1])).add(d[2].mul(d[2])).sqrt().sub(s.length);
    let up = d[0].mul(s.rise[0]).add(d[1].mul(s.rise[1])).add(d[2].mul(s.rise[2]));
    let rise = s.rise_margin.sub(up).max(V::splat(0.0));
    s.coef.mul(e.mul(e)).add(rise.mul(rise)).min(s.cap).neg()
}

/// One factor's two messages, for `simd::dispatch`.
struct Factor<'a> {
    pair: Pair<'a>,
    bone: LimbBone,
}

impl Kernel for Factor<'_> {
    type Out = ();
    #[inline(always)]
    fn run<V: F8>(self) {
        let b = self.bone;
        let shape = Shape {
            length: V::splat(b.length),
            coef: V::splat(b.coef),
            rise_margin: V::splat(b.rise_margin),
            rise: [V::splat(b.rise[0]), V::splat(b.rise[1]), V::splat(b.rise[2])],
            cap: V::splat(b.cap),
        };
        pairwise::messages::<V>(self.pair, |a, b| log_factor(a, b, &shape));
    }
}

/// Bindings in `@binding` order: params, limb_factors, limb_bones, positions, beliefs,
/// messages.
pub fn limb(params: &BpParams, limb_factors: &[[u32; 2]], limb_bones: &[LimbBone], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 2 * start) * m..(base + 2 * (start + count)) * m];
    slots.par_chunks_mut(2 * m).enumerate().for_each_init(Vec::new, |table, (i, out)| {
        let f = start + i;
        dispatch(Factor { pair: Pair { params, vars: limb_factors[f], positions, beliefs, out, table }, bone: limb_bones[f] })
    });
}
