//! CPU twin of `shaders/temporal.wgsl`: messages of the ternary temporal factors.
//!
//! One "workgroup" per factor: load the three variables' hypotheses and variable-to-factor
//! messages (belief minus this factor's last message), compute the 3M outputs, normalise each
//! message, write. Each output is a log-sum-exp over mid (or prev) of an inner sum over the
//! third variable (`Inner`), so log f is evaluated once per term and exp twice, not three
//! times each. Every log-sum-exp takes the maximum first and sums the exps in 8 lanes
//! (lane = index mod 8), exactly as each shader invocation does it.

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
/// of sigma over mid: per factor M^3 log f and 2 M^3 exps, instead of 3 M^3 of each.
#[derive(Default)]
struct Inner {
    rho: Vec<f32>,
    sigma: Vec<f32>,
    /// log f(p, j, n) of one mid state j, [p][n].
    slab: Vec<f32>,
}

impl Inner {
    #[inline(always)]
    fn fill(&mut self, l: &Loaded, m: usize, power: u32, coef: f32) {
        self.rho.resize(m * m, 0.0);
        self.sigma.resize(m * m, 0.0);
        self.slab.resize(m * m, 0.0);
        let next = [&l.x[2][..m], &l.y[2][..m], &l.z[2][..m]];
        let pt = |r: usize, k: usize| [l.x[r][k], l.y[r][k], l.z[r][k]];
        let (mu_prev, mu_next) = (&l.mu[0][..m], &l.mu[2][..m]);
        let mut x = [0.0f32; MAX_M];
        let x = &mut x[..m];
        let (mut mx, mut sum) = ([0.0f32; MAX_M], [0.0f32; MAX_M]);
        for j in 0..m {
            for (p, row) in self.slab.chunks_exact_mut(m).enumerate() {
                if power == 1 {
                    log_factor_row::<true>(row, next, pt(1, j), pt(0, p), coef);
                } else {
                    log_factor_row::<false>(row, next, pt(1, j), pt(0, p), coef);
                }
                x.copy_from_slice(row);
                (mx[p], sum[p]) = lse_parts(x, mu_next);
            }
            finish_lse(&mut self.rho[j * m..][..m], &mx[..m], &sum[..m]);
            // sigma[j][n]: the slab's columns, vectorised over n. Each column's lanes are
            // p mod 8, its terms in p order: the order of `lse_parts` along p.
            let col_max = &mut mx[..m];
            col_max.fill(f32::NEG_INFINITY);
            for (row, &mp) in self.slab.chunks_exact(m).zip(mu_prev) {
                for (c, &v) in col_max.iter_mut().zip(row) {
                    let t = v + mp;
                    *c = if t > *c { t } else { *c };
                }
            }
            let mut acc = [[0.0f32; MAX_M]; 8];
            for (p, (row, &mp)) in self.slab.chunks_exact(m).zip(mu_prev).enumerate() {
                for ((a, &v), &c) in acc[p % 8][..m].iter_mut().zip(row).zip(col_max.iter()) {
                    *a += exp((v + mp) - c);
                }
            }
            for (n, s) in sum[..m].iter_mut().enumerate() {
                *s = lanes(std::array::from_fn(|k| acc[k][n]));
            }
            finish_lse(&mut self.sigma[j * m..][..m], col_max, &sum[..m]);
        }
    }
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
    // The inner sums' buffers (3 M^2 floats) per rayon job, reused across its factors.
    slots.par_chunks_mut(3 * m).enumerate().for_each_init(Inner::default, |t, (i, out)| factor_best(params, factors[start + i], positions, beliefs, out, t));
}
