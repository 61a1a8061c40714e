//! What the pairwise factors (`collision.rs`, `limb.rs`) share, in the order their shaders
//! run it: both joints' hypotheses gathered relative to the first joint's first hypothesis
//! (so that f32 differences keep their precision far from the origin), the cavity messages
//! shifted to a maximum of 0, the log factor of every pair tabled once for both messages (the
//! shaders compute it in each: the same operations, so the same values), and the two messages
//! by log-sum-exp.

use super::simd::{F8, Plain, lse_columns, lse_row};
use super::{MAX_M, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::ln;

/// One pairwise factor: its variables, and its two message slots in `out`.
pub struct Pair<'a> {
    pub params: &'a BpParams,
    pub vars: [u32; 2],
    pub positions: &'a [[f32; 4]],
    pub beliefs: &'a [f32],
    pub out: &'a mut [f32],
    /// Scratch for the log factor of every (a, b) pair, [a][b].
    pub table: &'a mut Vec<f32>,
}

/// Writes the factor's two messages; `log_factor(a, b)` is the log factor of hypothesis a of
/// the first variable against 8 hypotheses b of the second (positions relative, as above).
#[inline(always)]
pub fn messages<V: F8>(pair: Pair, log_factor: impl Fn([V; 3], [V; 3]) -> V) {
    let Pair { params, vars, positions, beliefs, out, table } = pair;
    let m = params.m as usize;
    let mut pos = [[[0.0f32; MAX_M]; 3]; 2];
    let mut mu = [[0.0f32; MAX_M]; 2];
    let o = positions[vars[0] as usize * m];
    for r in 0..2 {
        let v = vars[r] as usize;
        for k in 0..m {
            let p = positions[v * m + k];
            for i in 0..3 {
                pos[r][i][k] = p[i] - o[i];
            }
            mu[r][k] = beliefs[v * m + k] - out[r * m + k];
        }
        let top = super::temporal::max_of(&mu[r][..m]);
        for k in 0..m {
            mu[r][k] -= top;
        }
    }
    table.resize(m * m, 0.0);
    for a in 0..m {
        let pa = std::array::from_fn(|i| V::splat(pos[0][i][a]));
        for b in (0..m).step_by(8) {
            let pb = std::array::from_fn(|i| V::load(&pos[1][i][b..]));
            log_factor(pa, pb).store(&mut table[a * m + b..]);
        }
    }
    // To a: over b of lf[a][b] + mu_b[b], lanes b mod 8; to b: over a of lf[a][b] + mu_a[a],
    // 8 outputs b at once.
    let lf = &*table;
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
