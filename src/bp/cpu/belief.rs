//! CPU twin of `shaders/belief.wgsl`: belief = data term + incoming messages (in slot order),
//! normalised; one invocation per variable.

use crate::bp::types::BpParams;
use crate::crf::{MAX_FACTORS_PER_VAR, NO_SLOT};
use crate::fastmath::normalise;
use rayon::prelude::*;

/// Bindings in `@binding` order: params, incoming, unary, messages, beliefs.
pub fn belief(params: &BpParams, incoming: &[[u32; MAX_FACTORS_PER_VAR]], unary: &[f32], messages: &[f32], beliefs: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    beliefs[start * m..(start + count) * m].par_chunks_mut(m).enumerate().for_each(|(i, b)| {
        let v = start + i;
        for k in 0..m {
            let mut x = unary[v * m + k];
            for &s in &incoming[v] {
                if s != NO_SLOT {
                    x += messages[s as usize * m + k];
                }
            }
            b[k] = x;
        }
        normalise(b);
    });
}
