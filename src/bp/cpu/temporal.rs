//! CPU twin of `shaders/temporal.wgsl`: messages of the ternary temporal factors.
//!
//! One "workgroup" per factor: load the three variables' hypotheses and variable-to-factor
//! messages (belief minus this factor's last message), compute the 3M outputs, normalise each
//! message, write. Output (role r, state a) is log-sum-exp over the other two variables' states
//! (b outer, c inner) of log f + mu_b + mu_c, with the maximum found first and the exps summed
//! in 8 lanes (lane = c mod 8), exactly as each shader invocation does it.

use super::{MAX_M, lanes};
use crate::bp::types::BpParams;
use crate::fastmath::{exp, ln, log_sum_exp};
use rayon::prelude::*;

/// Positions of one factor's three variables, structure of arrays.
struct Loaded {
    x: [[f32; MAX_M]; 3],
    y: [[f32; MAX_M]; 3],
    z: [[f32; MAX_M]; 3],
    mu: [[f32; MAX_M]; 3],
}

/// log f for the residual e = mid - (prev + next) / 2.
#[inline(always)]
fn log_factor(mid: [f32; 3], prev: [f32; 3], next: [f32; 3], coef: f32, power: u32) -> f32 {
    let ex = mid[0] - (prev[0] + next[0]) * 0.5;
    let ey = mid[1] - (prev[1] + next[1]) * 0.5;
    let ez = mid[2] - (prev[2] + next[2]) * 0.5;
    let r2 = ex * ex + ey * ey + ez * ez;
    if power == 1 { -coef * r2.sqrt() } else { -coef * r2 }
}

#[inline(always)]
fn at(l: &Loaded, role: usize, k: usize) -> [f32; 3] {
    [l.x[role][k], l.y[role][k], l.z[role][k]]
}

/// The unnormalised message entry for target `ROLE`, state `a`. `tmp` holds M*M scratch.
#[inline(always)]
fn entry<const ROLE: usize>(l: &Loaded, a: usize, m: usize, coef: f32, power: u32, tmp: &mut [f32]) -> f32 {
    // The other two roles, lower index first: b runs over `ob`, c over `oc`.
    let (ob, oc) = match ROLE {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let mut mx = f32::NEG_INFINITY;
    for b in 0..m {
        let mub = l.mu[ob][b];
        let row = &mut tmp[b * m..(b + 1) * m];
        for c in 0..m {
            let (mid, prev, next) = match ROLE {
                0 => (at(l, 1, b), at(l, 0, a), at(l, 2, c)),
                1 => (at(l, 1, a), at(l, 0, b), at(l, 2, c)),
                _ => (at(l, 1, c), at(l, 0, b), at(l, 2, a)),
            };
            let x = log_factor(mid, prev, next, coef, power) + mub + l.mu[oc][c];
            row[c] = x;
            mx = mx.max(x);
        }
    }
    let mut acc = [0.0f32; 8];
    for chunk in tmp[..m * m].chunks_exact(8) {
        for k in 0..8 {
            acc[k] += exp(chunk[k] - mx);
        }
    }
    mx + ln(lanes(acc))
}

fn factor(params: &BpParams, vars: [u32; 3], positions: &[[f32; 4]], beliefs: &[f32], out: &mut [f32]) {
    let m = params.m as usize;
    let mut l = Loaded { x: [[0.0; MAX_M]; 3], y: [[0.0; MAX_M]; 3], z: [[0.0; MAX_M]; 3], mu: [[0.0; MAX_M]; 3] };
    for r in 0..3 {
        let v = vars[r] as usize;
        for k in 0..m {
            let p = positions[v * m + k];
            l.x[r][k] = p[0];
            l.y[r][k] = p[1];
            l.z[r][k] = p[2];
            l.mu[r][k] = beliefs[v * m + k] - out[r * m + k];
        }
    }
    let mut tmp = vec![0.0f32; m * m];
    let mut raw = [[0.0f32; MAX_M]; 3];
    for a in 0..m {
        raw[0][a] = entry::<0>(&l, a, m, params.coef, params.power, &mut tmp);
        raw[1][a] = entry::<1>(&l, a, m, params.coef, params.power, &mut tmp);
        raw[2][a] = entry::<2>(&l, a, m, params.coef, params.power, &mut tmp);
    }
    for r in 0..3 {
        let z = log_sum_exp(&raw[r][..m]);
        for a in 0..m {
            out[r * m + a] = raw[r][a] - z;
        }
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
