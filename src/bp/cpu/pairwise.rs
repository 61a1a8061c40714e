//! What the pairwise factors (`collision.rs`, `limb.rs`) share, in the order their shaders
//! run it: both joints' hypotheses gathered relative to the first joint's first hypothesis
//! (so that f32 differences keep their precision far from the origin), the cavity messages
//! shifted to a maximum of 0, the log factor of every pair tabled once for both messages (the
//! shaders compute it in each: the same operations, so the same values), and the two messages
//! by log-sum-exp. Where the table spans at most `MAX_SCALED_SPAN` nats (both factors are
//! capped: the limbs' at `--limb-cap`, the collision's softplus at about 15 nats) the CPU sums
//! in the scaled exp domain instead, one exp per pair for both messages (e^(lf - max lf)) and
//! one per state (e^mu, mu <= 0): every sum then holds a term of at least e^-60, so what
//! underflows is below e^-27 of it, and the result is the log-sum-exp's to f32 rounding (the
//! shaders keep the log-sum-exps: 2 M^2 exps).

use super::simd::{F8, Plain, lse_columns, lse_row};
use super::{MAX_M, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::ln;

/// The widest table (largest minus smallest log factor, nats) summed in the scaled domain.
const MAX_SCALED_SPAN: f32 = 60.0;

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
    let (mut lo, mut hi) = (V::splat(f32::INFINITY), V::splat(f32::NEG_INFINITY));
    for a in 0..m {
        let pa = std::array::from_fn(|i| V::splat(pos[0][i][a]));
        for b in (0..m).step_by(8) {
            let pb = std::array::from_fn(|i| V::load(&pos[1][i][b..]));
            let lf = log_factor(pa, pb);
            lf.store(&mut table[a * m + b..]);
            (lo, hi) = (lf.min(lo), lf.max(hi));
        }
    }
    let lo = lo.array().iter().fold(f32::INFINITY, |a, &b| a.min(b));
    let hi = hi.array().iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let mut raw = [[0.0f32; MAX_M]; 2];
    if hi - lo <= MAX_SCALED_SPAN {
        scaled::<V>(table, m, hi, &mu, &mut raw);
    } else {
        log_sum_exps::<V>(table, m, &mu, &mut raw);
    }
    for r in 0..2 {
        write_message(&raw[r][..m], &mut out[r * m..(r + 1) * m], params.damping);
    }
}

/// Both messages as log-sum-exps, as the shaders take them: to a over b of lf[a][b] + mu_b[b],
/// lanes b mod 8; to b over a of lf[a][b] + mu_a[a], 8 outputs b at once.
#[inline(always)]
fn log_sum_exps<V: F8>(lf: &[f32], m: usize, mu: &[[f32; MAX_M]; 2], raw: &mut [[f32; MAX_M]; 2]) {
    for a in 0..m {
        let (mx, sum) = lse_row::<V, Plain>(m, f32::NEG_INFINITY, |b| V::load(&lf[a * m + b..]).add(V::load(&mu[1][b..])));
        raw[0][a] = mx + ln(sum);
    }
    for b in (0..m).step_by(8) {
        let (mx, sum) = lse_columns::<V, Plain>(m, f32::NEG_INFINITY, |r| V::load(&lf[r * m + b..]).add(V::splat(mu[0][r])));
        mx.add(sum.ln()).store(&mut raw[1][b..]);
    }
}

/// Both messages from a table spanning at most `MAX_SCALED_SPAN` below its largest value
/// `hi`: the table becomes e^(lf - hi) in place, then to a: hi + ln sum_b g[a][b] e^mu_b[b]
/// (lanes b mod 8), to b: hi + ln sum_a g[a][b] e^mu_a[a] (8 outputs b at once).
#[inline(always)]
fn scaled<V: F8>(table: &mut [f32], m: usize, hi: f32, mu: &[[f32; MAX_M]; 2], raw: &mut [[f32; MAX_M]; 2]) {
    for x in table.chunks_exact_mut(8) {
        V::load(x).sub(V::splat(hi)).exp_fused().store(x);
    }
    let mut w = [[0.0f32; MAX_M]; 2];
    for r in 0..2 {
        for k in (0..m).step_by(8) {
            V::load(&mu[r][k..]).exp_fused().store(&mut w[r][k..]);
        }
    }
    let g = &*table;
    for a in 0..m {
        let mut acc = V::splat(0.0);
        for b in (0..m).step_by(8) {
            acc = V::load(&g[a * m + b..]).mul_add(V::load(&w[1][b..]), acc);
        }
        raw[0][a] = hi + ln(acc.lane_sum());
    }
    // Every eight outputs b at once, over a in order (independent chains of multiply-adds).
    let mut acc = [V::splat(0.0); MAX_M / 8];
    for (a, row) in g.chunks_exact(m).enumerate() {
        let wa = V::splat(w[0][a]);
        for (k, x) in acc[..m / 8].iter_mut().enumerate() {
            *x = V::load(&row[8 * k..]).mul_add(wa, *x);
        }
    }
    for (k, x) in acc[..m / 8].iter().enumerate() {
        V::splat(hi).add(x.ln()).store(&mut raw[1][8 * k..]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bp::cpu::simd::Lanes;

    /// The scaled sums give the log-sum-exps' messages to f32 rounding, with cavity messages
    /// spanning 300 nats (most e^mu flush to 0) and a table spanning the full 60 nats.
    #[test]
    fn scaled_sums_match_the_log_sum_exps() {
        let m = 64;
        let mut rng = crate::rng::Stream::new(17, &[]);
        let table: Vec<f32> = (0..m * m).map(|_| (rng.uniform() * -MAX_SCALED_SPAN as f64) as f32).collect();
        let mut mu = [[0.0f32; MAX_M]; 2];
        for row in &mut mu {
            for x in &mut row[..m] {
                *x = (rng.uniform() * -300.0) as f32;
            }
            row[7] = 0.0;
        }
        let (mut exact, mut fast) = ([[0.0f32; MAX_M]; 2], [[0.0f32; MAX_M]; 2]);
        log_sum_exps::<Lanes>(&table, m, &mu, &mut exact);
        let hi = table.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        scaled::<Lanes>(&mut table.clone(), m, hi, &mu, &mut fast);
        for r in 0..2 {
            for k in 0..m {
                let (x, y) = (exact[r][k], fast[r][k]);
                assert!((x - y).abs() <= 2e-5 * x.abs().max(1.0), "message {r}, state {k}: {x} vs {y}");
            }
        }
    }
}
