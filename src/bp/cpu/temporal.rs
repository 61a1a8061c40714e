//! CPU twin of `shaders/temporal.wgsl`: messages of the ternary temporal factors.
//!
//! One "workgroup" per factor: load the three variables' hypotheses and variable-to-factor
//! messages (belief minus this factor's last message), compute the 3M outputs, normalise each
//! message, write. Output (role r, state a) is log-sum-exp over the other two variables' states
//! (b outer, c inner) of log f + mu_b + mu_c, with the maximum found first and the exps summed
//! in 8 lanes (lane = c mod 8), exactly as each shader invocation does it.

use super::{MAX_M, lanes, write_message};
use crate::bp::types::BpParams;
use crate::fastmath::{EXP_MIN_ARG, exp, ln};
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

/// One row b of the (b, c) table for a fixed target state: x[c] = log f + mu_b + mu_c, where
/// the residual is e = mid - (prev + next) / 2 and the c-indexed point `v` is `next` (with
/// `mid` = s, `prev` = q) or, when `V_IS_MID`, `mid` (with (prev + next) / 2 = h given).
/// A plain map over c, so that it vectorises; the arithmetic is the shader's.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row<const V_IS_MID: bool, const P1: bool>(x: &mut [f32], v: [&[f32]; 3], muc: &[f32], s: [f32; 3], q: [f32; 3], h: [f32; 3], mub: f32, coef: f32) {
    let n = x.len();
    let (vx, vy, vz, muc) = (&v[0][..n], &v[1][..n], &v[2][..n], &muc[..n]);
    for c in 0..n {
        let (ex, ey, ez) = if V_IS_MID {
            (vx[c] - h[0], vy[c] - h[1], vz[c] - h[2])
        } else {
            (s[0] - (q[0] + vx[c]) * 0.5, s[1] - (q[1] + vy[c]) * 0.5, s[2] - (q[2] + vz[c]) * 0.5)
        };
        let r2 = ex * ex + ey * ey + ez * ez;
        let lf = if P1 { -coef * r2.sqrt() } else { -coef * r2 };
        x[c] = lf + mub + muc[c];
    }
}

/// Log-sum-exp of a table whose length is a multiple of 8: the maximum, then the exps summed
/// in 8 lanes (lane = index mod 8) combined by `lanes`, as each shader invocation does it.
#[inline(always)]
pub(super) fn lse_lanes(x: &mut [f32]) -> f32 {
    let mut m8 = [f32::NEG_INFINITY; 8];
    for ch in x.chunks_exact(8) {
        for k in 0..8 {
            m8[k] = if ch[k] > m8[k] { ch[k] } else { m8[k] };
        }
    }
    let mx = m8.iter().fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    // A group of 8 whose exps are all exactly 0 (arguments below EXP_MIN_ARG) adds nothing:
    // compacting it away changes no bit of the lane sums, and about a third of the groups are
    // such on synthetic scenes (hypotheses far from the constant-velocity prediction).
    let mut live = 0;
    for ci in 0..x.len() / 8 {
        let ch = &x[ci * 8..ci * 8 + 8];
        let cmax = ch.iter().fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
        if cmax - mx >= EXP_MIN_ARG {
            x.copy_within(ci * 8..ci * 8 + 8, live * 8);
            live += 1;
        }
    }
    let x = &mut x[..live * 8];
    for v in x.iter_mut() {
        *v = exp(*v - mx);
    }
    let mut acc = [0.0f32; 8];
    for ch in x.chunks_exact(8) {
        for k in 0..8 {
            acc[k] += ch[k];
        }
    }
    mx + ln(lanes(acc))
}

/// The unnormalised message entry for target `ROLE`, state `a`: b runs over the lower-index
/// other role, c over the higher one. `tmp` holds M*M scratch.
#[inline(always)]
fn entry<const ROLE: usize, const P1: bool>(l: &Loaded, a: usize, m: usize, coef: f32, tmp: &mut [f32]) -> f32 {
    let (ob, oc) = match ROLE {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let v = [&l.x[oc][..], &l.y[oc][..], &l.z[oc][..]];
    let pt = |r: usize, k: usize| [l.x[r][k], l.y[r][k], l.z[r][k]];
    for (b, xrow) in tmp[..m * m].chunks_exact_mut(m).enumerate() {
        let mub = l.mu[ob][b];
        match ROLE {
            // e = M_b - (P_a + N_c) / 2
            0 => row::<false, P1>(xrow, v, &l.mu[oc], pt(1, b), pt(0, a), [0.0; 3], mub, coef),
            // e = M_a - (P_b + N_c) / 2
            1 => row::<false, P1>(xrow, v, &l.mu[oc], pt(1, a), pt(0, b), [0.0; 3], mub, coef),
            // e = M_c - (P_b + N_a) / 2
            _ => {
                let (p, n) = (pt(0, b), pt(2, a));
                let h = [(p[0] + n[0]) * 0.5, (p[1] + n[1]) * 0.5, (p[2] + n[2]) * 0.5];
                row::<true, P1>(xrow, v, &l.mu[oc], [0.0; 3], [0.0; 3], h, mub, coef)
            }
        }
    }
    lse_lanes(&mut tmp[..m * m])
}

#[inline(always)]
fn factor(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32]) {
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
    let mut tmp = vec![0.0f32; m * m];
    let mut raw = [[0.0f32; MAX_M]; 3];
    let coef = params.coef;
    for a in 0..m {
        if params.power == 1 {
            raw[0][a] = entry::<0, true>(&l, a, m, coef, &mut tmp);
            raw[1][a] = entry::<1, true>(&l, a, m, coef, &mut tmp);
            raw[2][a] = entry::<2, true>(&l, a, m, coef, &mut tmp);
        } else {
            raw[0][a] = entry::<0, false>(&l, a, m, coef, &mut tmp);
            raw[1][a] = entry::<1, false>(&l, a, m, coef, &mut tmp);
            raw[2][a] = entry::<2, false>(&l, a, m, coef, &mut tmp);
        }
    }
    for r in 0..3 {
        write_message(&raw[r][..m], &mut out[r * m..(r + 1) * m], params.damping);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn factor_avx2(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32]) {
    factor(params, vars, positions, beliefs, out)
}

fn factor_best(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked above); the code is the same, only wider.
        return unsafe { factor_avx2(params, vars, positions, beliefs, out) };
    }
    factor(params, vars, positions, beliefs, out)
}

/// Bindings in `@binding` order: params, factors, positions, beliefs, messages.
pub fn temporal(params: &BpParams, factors: &[[u32; 3]], positions: &[[f32; 4]], beliefs: &[f32], messages: &mut [f32]) {
    let m = params.m as usize;
    let (start, count) = (params.start as usize, params.count as usize);
    let base = params.slot_base as usize;
    let slots = &mut messages[(base + 3 * start) * m..(base + 3 * (start + count)) * m];
    slots.par_chunks_mut(3 * m).enumerate().for_each(|(i, out)| factor_best(params, factors[start + i], positions, beliefs, out));
}
