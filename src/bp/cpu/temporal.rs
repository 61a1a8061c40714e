//! CPU twin of `shaders/temporal.wgsl`: messages of the ternary temporal factors.
//!
//! One "workgroup" per factor: load the three variables' hypotheses and variable-to-factor
//! messages (belief minus this factor's last message), compute the 3M outputs, normalise each
//! message, write. Each output is a log-sum-exp over mid (or prev) of an inner sum over the
//! third variable (`Inner`), and the inner sums share each term's log f and exp, so both are
//! evaluated once per term instead of three times. Every sum runs in 8 lanes (lane = index
//! mod 8) in index order, exactly as each shader invocation does it.

use super::{MAX_M, lanes, ternary_log_factor, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::{exp_fused as exp, ln};
use rayon::prelude::*;

/// Maximum in index order (the shaders' order; max is exact in any order anyway).
pub(super) fn max_of(x: &[f32]) -> f32 {
    x.iter().fold(-3.0e38f32, |a, &b| if b > a { b } else { a })
}

/// Positions of one factor's three variables, structure of arrays.
struct Loaded {
    x: [[f32; MAX_M]; 3],
    y: [[f32; MAX_M]; 3],
    z: [[f32; MAX_M]; 3],
    mu: [[f32; MAX_M]; 3],
}

/// log f along one row: out[n] = log f(prev q, mid s, next n) over the next states.
#[inline(always)]
fn log_factor_row<const P1: bool>(out: &mut [f32], next: [&[f32]; 3], s: [f32; 3], q: [f32; 3], coef: f32) {
    let len = out.len();
    let (nx, ny, nz) = (&next[0][..len], &next[1][..len], &next[2][..len]);
    for c in 0..len {
        out[c] = ternary_log_factor::<P1>(q, s, [nx[c], ny[c], nz[c]], coef);
    }
}

/// Log-sum-exp of x[k] + mu[k] (x overwritten), length a multiple of 8: the maximum, then
/// the exps summed in 8 lanes (lane = k mod 8) combined by `lanes`, as the shader does it.
/// Returned as (maximum, sum): the result is maximum + ln(sum).
/// Each pass is a plain loop over a slice: the shape that vectorises.
#[inline(always)]
fn lse_parts(x: &mut [f32], mu: &[f32]) -> (f32, f32) {
    let mu = &mu[..x.len()];
    for (v, u) in x.iter_mut().zip(mu) {
        *v += u;
    }
    let mut m8 = [f32::NEG_INFINITY; 8];
    for x8 in x.chunks_exact(8) {
        for k in 0..8 {
            m8[k] = if x8[k] > m8[k] { x8[k] } else { m8[k] };
        }
    }
    let mx = max_of(&m8);
    for v in x.iter_mut() {
        *v = exp(*v - mx);
    }
    let mut acc = [0.0f32; 8];
    for x8 in x.chunks_exact(8) {
        for k in 0..8 {
            acc[k] += x8[k];
        }
    }
    (mx, lanes(acc))
}

/// out[i] = max[i] + ln(sum[i]) as one vector loop (a log per row would run one lane wide).
#[inline(always)]
fn finish_lse(out: &mut [f32], max: &[f32], sum: &[f32]) {
    for ((o, &mx), &s) in out.iter_mut().zip(max).zip(sum) {
        *o = mx + ln(s);
    }
}

#[inline(always)]
fn factor(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32], inner: &mut Inner) {
    let m = params.m as usize;
    let mut l = Loaded { x: [[0.0; MAX_M]; 3], y: [[0.0; MAX_M]; 3], z: [[0.0; MAX_M]; 3], mu: [[0.0; MAX_M]; 3] };
    // Coordinates relative to the middle variable's first hypothesis: the residual is a small
    // difference of points metres from the origin, and in f32 it would otherwise lose about
    // 3e-7 m, 4e-4 nats of a -1250/m factor.
    let o = positions[vars[1] as usize * m];
    for r in 0..3 {
        let v = vars[r] as usize;
        for k in 0..m {
            let p = positions[v * m + k];
            l.x[r][k] = p[0] - o[0];
            l.y[r][k] = p[1] - o[1];
            l.z[r][k] = p[2] - o[2];
            l.mu[r][k] = beliefs[v * m + k] - out[r * m + k];
        }
        // Shift each incoming message to a maximum of 0: the output is normalised, so this
        // changes nothing mathematically, and it keeps the sums small where f32 is precise.
        let top = max_of(&l.mu[r][..m]);
        for k in 0..m {
            l.mu[r][k] -= top;
        }
    }
    inner.fill(&l, m, params.power, params.coef);
    let mut raw = [[0.0f32; MAX_M]; 3];
    let (mut mx, mut sum) = ([[0.0f32; MAX_M]; 3], [[0.0f32; MAX_M]; 3]);
    let mut x = [0.0f32; MAX_M];
    let x = &mut x[..m];
    let (mu_prev, mu_mid) = (&l.mu[0][..m], &l.mu[1][..m]);
    for a in 0..m {
        // Role 0 (prev = a): over mid j of rho[j][a] + mu_mid[j]; role 1 (mid = a): over prev p
        // of rho[a][p] + mu_prev[p]; role 2 (next = a): over mid j of sigma[j][a] + mu_mid[j].
        x.iter_mut().enumerate().for_each(|(j, v)| *v = inner.rho[j * m + a]);
        (mx[0][a], sum[0][a]) = lse_parts(x, mu_mid);
        x.copy_from_slice(&inner.rho[a * m..][..m]);
        (mx[1][a], sum[1][a]) = lse_parts(x, mu_prev);
        x.iter_mut().enumerate().for_each(|(j, v)| *v = inner.sigma[j * m + a]);
        (mx[2][a], sum[2][a]) = lse_parts(x, mu_mid);
    }
    for r in 0..3 {
        finish_lse(&mut raw[r][..m], &mx[r][..m], &sum[r][..m]);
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
    /// log f(p, j, n) of one mid state j, [p][n].
    slab: Vec<f32>,
}

/// e^-64 (bit pattern, as in temporal.wgsl). A scaled sum's missing terms are each below e^-87
/// of its scale and at most M = 128 of them, its 8 lanes start at 2^-126 (so that no sum is
/// ever subnormal): above this their total is below 2^-24 of the sum, f32's rounding.
const TRUSTED_SUM: f32 = f32::from_bits(0x114b_4ea4);
/// An untrusted sum is below its scale + ln(e^-64 + 128 e^-87 + 8 * 2^-126) < scale - 63.
const UNTRUSTED_BOUND: f32 = -63.0;
/// A term at least this far below the largest term of a log-sum-exp over M <= 128 terms changes
/// it by less than e^-29 relative: nothing in f32.
const NEGLIGIBLE_NATS: f32 = 34.0;
/// The bound of a trusted sum: below any real one, finite (WGSL has no infinities).
const TRUSTED: f32 = -3.0e38;

impl Inner {
    #[inline(always)]
    fn fill(&mut self, l: &Loaded, m: usize, power: u32, coef: f32) {
        for v in [&mut self.rho, &mut self.sigma, &mut self.rho_bound, &mut self.sigma_bound, &mut self.slab] {
            v.resize(m * m, 0.0);
        }
        let mut e_next = [0.0f32; MAX_M];
        for (e, &u) in e_next.iter_mut().zip(&l.mu[2][..m]) {
            *e = exp(u);
        }
        for j in 0..m {
            self.scaled_slab(l, m, power, coef, j, &e_next[..m]);
        }
        self.refine(l, m, power, coef);
    }

    /// rho[j][..] and sigma[j][..] in the scaled exp domain, with their bounds.
    #[inline(always)]
    fn scaled_slab(&mut self, l: &Loaded, m: usize, power: u32, coef: f32, j: usize, e_next: &[f32]) {
        let mu_prev = &l.mu[0][..m];
        let mut row_max = [0.0f32; MAX_M];
        for (p, row) in self.slab.chunks_exact_mut(m).enumerate() {
            log_factor_along_next(row, l, power, coef, p, j);
            row_max[p] = max8(row);
        }
        let mut scale = [0.0f32; MAX_M];
        for p in 0..m {
            scale[p] = row_max[p] + mu_prev[p];
        }
        let top = max_of(&scale[..m]);
        let mut weight = [0.0f32; MAX_M];
        for p in 0..m {
            weight[p] = exp(scale[p] - top);
        }
        // One pass over the slab: each term's exp goes to its row's sum (lanes n mod 8) and to
        // its column's (lanes p mod 8).
        let (mut g, mut row_sum) = ([0.0f32; MAX_M], [0.0f32; MAX_M]);
        let g = &mut g[..m];
        let mut col = [[f32::MIN_POSITIVE; MAX_M]; 8];
        for (p, row) in self.slab.chunks_exact(m).enumerate() {
            let c = row_max[p];
            for (g, &v) in g.iter_mut().zip(row) {
                *g = exp(v - c);
            }
            let mut lane = [f32::MIN_POSITIVE; 8];
            for (g8, e8) in g.chunks_exact(8).zip(e_next.chunks_exact(8)) {
                for k in 0..8 {
                    lane[k] = g8[k].mul_add(e8[k], lane[k]);
                }
            }
            row_sum[p] = lanes(lane);
            let w = weight[p];
            for (a, &g) in col[p % 8][..m].iter_mut().zip(g.iter()) {
                *a = g.mul_add(w, *a);
            }
        }
        finish_lse(&mut self.rho[j * m..][..m], &row_max[..m], &row_sum[..m]);
        let mut col_sum = [0.0f32; MAX_M];
        for (n, s) in col_sum[..m].iter_mut().enumerate() {
            *s = lanes(std::array::from_fn(|k| col[k][n]));
        }
        finish_lse(&mut self.sigma[j * m..][..m], &[top; MAX_M][..m], &col_sum[..m]);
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
    fn refine(&mut self, l: &Loaded, m: usize, power: u32, coef: f32) {
        let (mu_prev, mu_mid, mu_next) = (&l.mu[0][..m], &l.mu[1][..m], &l.mu[2][..m]);
        let trusted_max = |vals: &[f32], bounds: &[f32], mu: &[f32], i: usize, along_j: bool| -> f32 {
            let mut mx = -3.0e38f32;
            for k in 0..m {
                let idx = if along_j { k * m + i } else { i * m + k };
                if bounds[idx] == TRUSTED && vals[idx] + mu[k] > mx {
                    mx = vals[idx] + mu[k];
                }
            }
            mx
        };
        let mut to_mid = [0.0f32; MAX_M];
        let mut to_prev = [0.0f32; MAX_M];
        let mut to_next = [0.0f32; MAX_M];
        for i in 0..m {
            to_mid[i] = trusted_max(&self.rho, &self.rho_bound, mu_prev, i, false);
            to_prev[i] = trusted_max(&self.rho, &self.rho_bound, mu_mid, i, true);
            to_next[i] = trusted_max(&self.sigma, &self.sigma_bound, mu_mid, i, true);
        }
        let mut x = [0.0f32; MAX_M];
        let x = &mut x[..m];
        for j in 0..m {
            for p in 0..m {
                let b = self.rho_bound[j * m + p];
                if b + mu_prev[p] > to_mid[j] - NEGLIGIBLE_NATS || b + mu_mid[j] > to_prev[p] - NEGLIGIBLE_NATS {
                    log_factor_along_next(x, l, power, coef, p, j);
                    let (mx, s) = lse_parts(x, mu_next);
                    self.rho[j * m + p] = mx + ln(s);
                }
            }
            for n in 0..m {
                let b = self.sigma_bound[j * m + n];
                if b + mu_mid[j] > to_next[n] - NEGLIGIBLE_NATS {
                    // The column's log f along prev: the same bits as the slab's.
                    let prev = [&l.x[0][..m], &l.y[0][..m], &l.z[0][..m]];
                    let s_pt = [l.x[1][j], l.y[1][j], l.z[1][j]];
                    let n_pt = [l.x[2][n], l.y[2][n], l.z[2][n]];
                    if power == 1 {
                        log_factor_row::<true>(x, prev, s_pt, n_pt, coef);
                    } else {
                        log_factor_row::<false>(x, prev, s_pt, n_pt, coef);
                    }
                    let (mx, s) = lse_parts(x, mu_prev);
                    self.sigma[j * m + n] = mx + ln(s);
                }
            }
        }
    }
}

/// out[n] = log f(prev p, mid j, next n) over the next states.
#[inline(always)]
fn log_factor_along_next(out: &mut [f32], l: &Loaded, power: u32, coef: f32, p: usize, j: usize) {
    let m = out.len();
    let next = [&l.x[2][..m], &l.y[2][..m], &l.z[2][..m]];
    let (s, q) = ([l.x[1][j], l.y[1][j], l.z[1][j]], [l.x[0][p], l.y[0][p], l.z[0][p]]);
    if power == 1 {
        log_factor_row::<true>(out, next, s, q, coef);
    } else {
        log_factor_row::<false>(out, next, s, q, coef);
    }
}

/// Maximum of a row (length a multiple of 8) in 8 lanes: the shape that vectorises.
#[inline(always)]
fn max8(x: &[f32]) -> f32 {
    let mut m8 = [f32::NEG_INFINITY; 8];
    for x8 in x.chunks_exact(8) {
        for k in 0..8 {
            m8[k] = if x8[k] > m8[k] { x8[k] } else { m8[k] };
        }
    }
    max_of(&m8)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn factor_avx2(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32], inner: &mut Inner) {
    factor(params, vars, positions, beliefs, out, inner)
}

fn factor_best(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32], inner: &mut Inner) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA (checked above); the code is the same, only
        // wider (mul_add is fused either way).
        return unsafe { factor_avx2(params, vars, positions, beliefs, out, inner) };
    }
    factor(params, vars, positions, beliefs, out, inner)
}

/// Bindings in `@binding` order: params, factors, positions, beliefs, messages.
pub fn temporal(params: &BpParams, factors: &[[u32; 3]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 3 * start) * m..(base + 3 * (start + count)) * m];
    // The inner sums' buffers (5 M^2 floats) per rayon job, reused across its factors.
    slots.par_chunks_mut(3 * m).enumerate().for_each_init(Inner::default, |t, (i, out)| factor_best(params, factors[start + i], positions, beliefs, out, t));
}

