//! CPU twin of `shaders/temporal.wgsl`: messages of the ternary temporal factors.
//!
//! One "workgroup" per factor: load the three variables' hypotheses and variable-to-factor
//! messages (belief minus this factor's last message), compute the 3M outputs, normalise each
//! message, write. Each output is a log-sum-exp over mid (or prev) of an inner sum over the
//! third variable (`Inner`), and the inner sums share each term's log f and exp, so both are
//! evaluated once per term instead of three times. Every sum runs in 8 lanes (lane = index
//! mod 8) in index order, exactly as each shader invocation does it; here the 8 lanes are one
//! `F8` (`simd.rs`), M a multiple of 8.

use super::simd::{Base2, F8, Fused, Kernel, dispatch, lane_tree, lse_columns, lse_row};
use super::{MAX_M, Points, ternary_residual2, ternary_root, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::{LN2, LOG2E, ln};
use rayon::prelude::*;

/// Maximum in index order (the shaders' order; max is exact in any order anyway).
pub(super) fn max_of(x: &[f32]) -> f32 {
    x.iter().fold(-3.0e38f32, |a, &b| if b > a { b } else { a })
}

/// One factor's points and variable-to-factor messages.
struct Loaded {
    p: Points,
    mu: [[f32; MAX_M]; 3],
}

/// out[i] = max[i] + ln(sum[i]).
#[inline(always)]
fn finish_lse<V: F8>(out: &mut [f32], max: &[f32], sum: &[f32]) {
    for i in (0..out.len()).step_by(8) {
        V::load(&max[i..]).add(V::load(&sum[i..]).ln()).store(&mut out[i..]);
    }
}

#[inline(always)]
fn factor<V: F8>(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32], inner: &mut Inner) {
    let m = params.m as usize;
    let mut l = Loaded { p: Points::of(positions, m, vars.map(|v| v as usize)), mu: [[0.0; MAX_M]; 3] };
    for r in 0..3 {
        let v = vars[r] as usize;
        for k in 0..m {
            l.mu[r][k] = beliefs[v * m + k] - out[r * m + k];
        }
        // Shift each incoming message to a maximum of 0: the output is normalised, so this
        // changes nothing mathematically, and it keeps the sums small where f32 is precise.
        let top = max_of(&l.mu[r][..m]);
        for k in 0..m {
            l.mu[r][k] -= top;
        }
    }
    if params.power == 1 {
        inner.fill::<V, true>(&l, m, params.coef);
    } else {
        inner.fill::<V, false>(&l, m, params.coef);
    }
    // Role 0 (prev = a): over mid j of rho[j][a] + mu_mid[j]; role 1 (mid = a): over prev p of
    // rho[a][p] + mu_prev[p]; role 2 (next = a): over mid j of sigma[j][a] + mu_mid[j].
    let mut raw = [[0.0f32; MAX_M]; 3];
    let (mu_prev, mu_mid) = (&l.mu[0][..m], &l.mu[1][..m]);
    for a in (0..m).step_by(8) {
        for (r, inner_sum) in [(0, &inner.rho), (2, &inner.sigma)] {
            let (mx, sum) = lse_columns::<V, Fused>(m, -3.0e38, |j| V::load(&inner_sum[j * m + a..]).add(V::splat(mu_mid[j])));
            mx.add(sum.ln()).store(&mut raw[r][a..]);
        }
    }
    for a in 0..m {
        let (mx, sum) = lse_row::<V, Fused>(m, -3.0e38, |i| V::load(&inner.rho[a * m + i..]).add(V::load(&mu_prev[i..])));
        raw[1][a] = mx + ln(sum);
    }
    for r in 0..3 {
        write_message(&raw[r][..m], &mut out[r * m..(r + 1) * m], params.damping);
    }
}

/// A factor's inner sums (prev p, mid j, next n), which its three messages share:
/// rho[j][p] = ln sum_n f(p, j, n) e^mu_next[n] and sigma[j][n] = ln sum_p f(p, j, n) e^mu_prev[p].
/// The messages to prev and mid are sums of rho over mid and prev, the message to next a sum
/// of sigma over mid.
///
/// Both are summed in the scaled exp domain, one mid state's slab of log f at a time, so that
/// each term costs one exp: g = e^(log f - c_p) with c_p the row's largest log f,
/// rho = c_p + ln sum_n g e^mu_next[n], sigma = W + ln sum_p g w_p with
/// w_p = e^(c_p + mu_prev[p] - W) and W = max_p (c_p + mu_prev[p]). Factors below e^-87 are 0
/// (`exp`), so a sum may miss terms below e^-87 of its scale; a sum below `TRUSTED_SUM` of its
/// scale is not trusted. Such a sum is redone as a log-sum-exp with its own maximum, unless it is
/// provably negligible in every message it feeds (`refine`).
#[derive(Default)]
struct Inner {
    rho: Vec<f32>,
    sigma: Vec<f32>,
    /// Where a scaled sum was not trusted, an upper bound of its true value (its scale +
    /// `UNTRUSTED_BOUND`); `TRUSTED` where it is. [j][p] and [j][n], as rho and sigma.
    rho_bound: Vec<f32>,
    sigma_bound: Vec<f32>,
    /// r2 of one mid state j, [p][n].
    slab: Vec<f32>,
    /// The untrusted sums `refine` redoes, as j m + p and j m + n.
    redo_rho: Vec<usize>,
    redo_sigma: Vec<usize>,
}

// The trust bounds, shared with temporal.wgsl (`bp/types.rs`). TRUSTED_SUM, e^-64: a scaled
// sum's missing terms are each below e^-86.6 of its scale (2^-125, where `exp2_nonpositive`
// gives 0; e^mu and the weights stop at e^-87) and at most M = 128 of them, its 8 lanes start
// at 2^-126 (so that no sum is ever subnormal): above e^-64 their total is below 2^-24 of the
// sum, f32's rounding. UNTRUSTED_BOUND: an untrusted sum is below its scale + ln(e^-64 + 128
// e^-86.6 + 8 * 2^-126) < scale - 63. NEGLIGIBLE_NATS: a term at least this far below the
// largest of a log-sum-exp over M <= 128 terms changes it by less than e^-29 relative.
// TRUSTED: the bound of a trusted sum, below any real one and finite (WGSL has no infinities).
use crate::bp::types::{NEGLIGIBLE_NATS, TRUSTED, TRUSTED_SUM, UNTRUSTED_BOUND};

impl Inner {
    #[inline(always)]
    fn fill<V: F8, const P1: bool>(&mut self, l: &Loaded, m: usize, coef: f32) {
        for v in [&mut self.rho, &mut self.sigma, &mut self.rho_bound, &mut self.sigma_bound, &mut self.slab] {
            v.resize(m * m, 0.0);
        }
        let mut e_next = [0.0f32; MAX_M];
        for i in (0..m).step_by(8) {
            V::load(&l.mu[2][i..]).exp_fused().store(&mut e_next[i..]);
        }
        for j in 0..m {
            self.scaled_slab::<V, P1>(l, m, coef, j, &e_next[..m]);
        }
        self.refine::<V, P1>(l, m, coef);
    }

    /// rho[j][..] and sigma[j][..] in the scaled exp domain, with their bounds. The exps are
    /// taken in base 2: g = 2^(A r^power - c2_p), A = -coef log2(e), c2_p the row's largest
    /// A r^power (`exp2_nonpositive`); c_p = c2_p ln 2 in nats.
    #[inline(always)]
    fn scaled_slab<V: F8, const P1: bool>(&mut self, l: &Loaded, m: usize, coef: f32, j: usize, e_next: &[f32]) {
        let mu_prev = &l.mu[0][..m];
        let a2 = V::splat(-coef * LOG2E);
        let s = l.p.splat::<V>(1, j);
        // Pass 1: the slab's r2, and each row's smallest, where log f is largest (coef > 0:
        // log f falls with r2, and rounding keeps that order).
        let (mut row_max, mut row_max2) = ([0.0f32; MAX_M], [0.0f32; MAX_M]);
        for (p, row) in self.slab.chunks_exact_mut(m).enumerate() {
            let q = l.p.splat::<V>(0, p);
            let mut lo = V::splat(f32::INFINITY);
            for i in (0..m).step_by(8) {
                let r2 = ternary_residual2(q, s, l.p.load::<V>(2, i));
                r2.store(&mut row[i..]);
                lo = r2.min(lo);
            }
            let lo = lo.array().iter().fold(f32::INFINITY, |a, &b| a.min(b));
            row_max2[p] = a2.mul(ternary_root::<V, P1>(V::splat(lo))).array()[0];
            row_max[p] = row_max2[p] * LN2;
        }
        let mut scale = [0.0f32; MAX_M];
        for p in 0..m {
            scale[p] = row_max[p] + mu_prev[p];
        }
        let top = max_of(&scale[..m]);
        let mut weight = [0.0f32; MAX_M];
        for i in (0..m).step_by(8) {
            V::load(&scale[i..]).sub(V::splat(top)).exp_fused().store(&mut weight[i..]);
        }
        // Pass 2, over the slab once: each term's exp goes to its row's sum (lanes n mod 8) and
        // to its column's (lanes p mod 8).
        let mut row_sum = [0.0f32; MAX_M];
        let mut col = [[f32::MIN_POSITIVE; MAX_M]; 8];
        for (p, row) in self.slab.chunks_exact(m).enumerate() {
            let (c2, w) = (V::splat(-row_max2[p]), V::splat(weight[p]));
            let col = &mut col[p % 8];
            let mut lane = V::splat(f32::MIN_POSITIVE);
            for i in (0..m).step_by(8) {
                let g = ternary_root::<V, P1>(V::load(&row[i..])).mul_add(a2, c2).exp2_nonpositive();
                lane = g.mul_add(V::load(&e_next[i..]), lane);
                g.mul_add(w, V::load(&col[i..])).store(&mut col[i..]);
            }
            row_sum[p] = lane.lane_sum();
        }
        finish_lse::<V>(&mut self.rho[j * m..][..m], &row_max[..m], &row_sum[..m]);
        let mut col_sum = [0.0f32; MAX_M];
        for i in (0..m).step_by(8) {
            lane_tree(std::array::from_fn(|k| V::load(&col[k][i..]))).store(&mut col_sum[i..]);
        }
        finish_lse::<V>(&mut self.sigma[j * m..][..m], &[top; MAX_M][..m], &col_sum[..m]);
        for p in 0..m {
            self.rho_bound[j * m + p] = if row_sum[p] >= TRUSTED_SUM { TRUSTED } else { row_max[p] + UNTRUSTED_BOUND };
        }
        for n in 0..m {
            self.sigma_bound[j * m + n] = if col_sum[n] >= TRUSTED_SUM { TRUSTED } else { top + UNTRUSTED_BOUND };
        }
    }

    /// Redo the untrusted inner sums that can matter. rho[j][p] feeds the message to mid j (with
    /// mu_prev[p]) and to prev p (with mu_mid[j]), sigma[j][n] the message to next n (with
    /// mu_mid[j]). An untrusted sum whose bound is `NEGLIGIBLE_NATS` below the largest trusted
    /// term of each of them keeps its scaled value; the others become exact log-sum-exps. The
    /// maxima are taken over trusted sums only, before any is redone: the same on every engine.
    #[inline(always)]
    fn refine<V: F8, const P1: bool>(&mut self, l: &Loaded, m: usize, coef: f32) {
        let (mu_prev, mu_mid) = (&l.mu[0][..m], &l.mu[1][..m]);
        // Largest trusted term of each message: to mid j over p, to prev p over j (rho), to
        // next n over j (sigma), in loops over contiguous rows.
        let (mut to_mid, mut to_prev, mut to_next) = ([TRUSTED; MAX_M], [TRUSTED; MAX_M], [TRUSTED; MAX_M]);
        let trusted = V::splat(TRUSTED);
        for j in 0..m {
            let (rho, rb) = (&self.rho[j * m..][..m], &self.rho_bound[j * m..][..m]);
            let (sigma, sb) = (&self.sigma[j * m..][..m], &self.sigma_bound[j * m..][..m]);
            let mid = V::splat(mu_mid[j]);
            let mut mx = trusted;
            for i in (0..m).step_by(8) {
                let (r, t) = (V::load(&rho[i..]), V::load(&rb[i..]));
                mx = t.select_eq(trusted, r.add(V::load(&mu_prev[i..])), trusted).max(mx);
                t.select_eq(trusted, r.add(mid), trusted).max(V::load(&to_prev[i..])).store(&mut to_prev[i..]);
                let (sg, st) = (V::load(&sigma[i..]), V::load(&sb[i..]));
                st.select_eq(trusted, sg.add(mid), trusted).max(V::load(&to_next[i..])).store(&mut to_next[i..]);
            }
            to_mid[j] = mx.lane_max();
        }
        let (redo_rho, redo_sigma) = (&mut self.redo_rho, &mut self.redo_sigma);
        redo_rho.clear();
        redo_sigma.clear();
        for j in 0..m {
            for p in 0..m {
                let b = self.rho_bound[j * m + p];
                if b + mu_prev[p] > to_mid[j] - NEGLIGIBLE_NATS || b + mu_mid[j] > to_prev[p] - NEGLIGIBLE_NATS {
                    redo_rho.push(j * m + p);
                }
            }
            for n in 0..m {
                if self.sigma_bound[j * m + n] + mu_mid[j] > to_next[n] - NEGLIGIBLE_NATS {
                    redo_sigma.push(j * m + n);
                }
            }
        }
        redo::<V, P1>(&mut self.rho, &self.redo_rho, l, m, coef, 0, 2);
        redo::<V, P1>(&mut self.sigma, &self.redo_sigma, l, m, coef, 2, 0);
    }
}

/// Redo inner sums exactly: `sums[i]` for i = j m + o in `list`, o a state of role `outer`
/// (rho: prev, sigma: next), over the states k of role `summed`, as log-sum-exps in base 2 of
/// y = A r^power + mu[k] log2(e), A = -coef log2(e) as in the scaled sums. Eight sums at a time,
/// one per lane, each in the order one shader invocation takes: the maximum, then the lanes
/// k mod 8, combined by `lanes`; the result max ln 2 + ln(sum), fused.
#[inline(always)]
fn redo<V: F8, const P1: bool>(sums: &mut [f32], list: &[usize], l: &Loaded, m: usize, coef: f32, outer: usize, summed: usize) {
    let a2 = V::splat(-coef * LOG2E);
    let mut mu2 = [0.0f32; MAX_M];
    for k in 0..m {
        mu2[k] = l.mu[summed][k] * LOG2E;
    }
    let mut y = [V::splat(0.0); MAX_M];
    for batch in list.chunks(8) {
        // Lane t holds sum batch[t] (the last repeated to fill the lanes): mid j = i / m and
        // outer state i % m.
        let (mut s, mut o) = ([[0.0f32; 8]; 3], [[0.0f32; 8]; 3]);
        for t in 0..8 {
            let i = batch[t.min(batch.len() - 1)];
            for (c, coord) in [&l.p.x, &l.p.y, &l.p.z].into_iter().enumerate() {
                s[c][t] = coord[1][i / m];
                o[c][t] = coord[outer][i % m];
            }
        }
        let (s, o) = ([V::load(&s[0]), V::load(&s[1]), V::load(&s[2])], [V::load(&o[0]), V::load(&o[1]), V::load(&o[2])]);
        for k in 0..m {
            // The outer point plus the summed one: the slab's sum (addition commutes), its bits.
            y[k] = ternary_root::<V, P1>(ternary_residual2(o, s, l.p.splat::<V>(summed, k))).mul_add(a2, V::splat(mu2[k]));
        }
        let (mx, sum) = lse_columns::<V, Base2>(m, -3.0e38, |k| y[k]);
        let r = mx.mul_add(V::splat(LN2), sum.ln()).array();
        for (t, &i) in batch.iter().enumerate() {
            sums[i] = r[t];
        }
    }
}

/// One factor's messages, for `simd::dispatch`.
struct Factor<'a> {
    params: &'a BpParams,
    vars: [u32; 3],
    positions: &'a [[f32; 4]],
    beliefs: &'a [f32],
    out: &'a mut [f32],
    inner: &'a mut Inner,
}

impl Kernel for Factor<'_> {
    type Out = ();
    #[inline(always)]
    fn run<V: F8>(self) {
        factor::<V>(self.params, self.vars, self.positions, self.beliefs, self.out, self.inner)
    }
}

/// Bindings in `@binding` order: params, temporal_factors, positions, beliefs, messages (the
/// shader's temporal_scratch is each task's own memory here).
pub fn temporal(params: &BpParams, temporal_factors: &[[u32; 3]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 3 * start) * m..(base + 3 * (start + count)) * m];
    // The inner sums' buffers (5 M^2 floats) per rayon job, reused across its factors.
    slots.par_chunks_mut(3 * m).enumerate().for_each_init(Inner::default, |inner, (i, out)| {
        dispatch(Factor { params, vars: temporal_factors[start + i], positions, beliefs, out, inner })
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The portable lanes and the AVX2 register give the same messages, bit for bit, on a
    /// factor with sharp messages (so that `refine` runs) and both powers.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn both_lane_kinds_give_the_same_bits() {
        if !crate::bp::cpu::simd::avx2_for_test() {
            return;
        }
        let m = 32;
        let mut rng = crate::rng::Stream::new(7, &[]);
        // A tight cluster and outliers 20 cm out, as the bench instances' hypotheses.
        let positions: Vec<[f32; 4]> = (0..3 * m)
            .map(|k| {
                let sd = if k % 4 == 3 { 0.2 } else { 0.015 };
                [(rng.normal() * sd + 1.0) as f32, (rng.normal() * sd) as f32, (rng.normal() * sd + 0.9) as f32, 0.0]
            })
            .collect();
        let beliefs: Vec<f32> = (0..3 * m).map(|_| (rng.normal() * 60.0) as f32).collect();
        for power in [1, 2] {
            let params = BpParams { m: m as u32, power, coef: 1250.0, count: 1, ..Default::default() };
            let init: Vec<f32> = (0..3 * m).map(|_| rng.normal() as f32).collect();
            let (mut portable, mut avx2) = (init.clone(), init);
            let (mut a, mut b) = (Inner::default(), Inner::default());
            let vars = [0, 1, 2];
            Factor { params: &params, vars, positions: &positions, beliefs: &beliefs, out: &mut portable, inner: &mut a }.run::<crate::bp::cpu::simd::Lanes>();
            // SAFETY: AVX2 and FMA are present (checked above).
            unsafe { crate::bp::cpu::simd::run_avx2(Factor { params: &params, vars, positions: &positions, beliefs: &beliefs, out: &mut avx2, inner: &mut b }) };
            let redone = a.rho_bound.iter().chain(&a.sigma_bound).filter(|&&x| x != TRUSTED).count();
            assert!(redone > 0, "power {power}: no untrusted sum, refine untested");
            for (k, (x, y)) in portable.iter().zip(&avx2).enumerate() {
                assert_eq!(x.to_bits(), y.to_bits(), "power {power}, output {k}: {x} vs {y}");
            }
        }
    }
}
