//! CPU twin of `shaders/chain.wgsl`: the messages of a block of consecutive temporal factors
//! of one joint (`crf::Blocks`), solved exactly by forward-backward on pairs of frames.
//!
//! Two ternary factors in a row share two variables, so loopy BP on them does not settle (see
//! docs/DESIGN.md). On the pair states (x[i-1], x[i]) the block is a chain: with phi[i] the
//! variable's other evidence (data term + collision messages, in slot order, shifted to a
//! maximum of 0: read without the temporal slots, which other blocks of the same dispatch may
//! be writing) and L[i] the log factor centred on variable i,
//!   alpha[1](a, b)   = phi[0](a) + phi[1](b) + S_left(a, b)
//!   alpha[i+1](b, c) = phi[i+1](c) + lse_a (alpha[i](a, b) + L[i](a, b, c))
//!   beta[n-1] = S_right,   beta[i](a, b) = lse_c (L[i](a, b, c) + phi[i+1](c) + beta[i+1](b, c))
//! and variable i's marginal is lse over the other member of pair i of alpha[i] + beta[i].
//! The message to variable i is that marginal minus phi[i], for the variables the block owns
//! (all but the last two where a block follows). S_left and S_right are the separator messages
//! the neighbouring blocks of the chain sent in the previous iteration on the shared pairs (0
//! at a chain's end or before any was sent); a block sends alpha[n-1] less its phi to the right
//! and beta[1] to the left. Each alpha and beta is shifted to
//! a maximum of 0 after it is computed (a chain of hundreds of frames would otherwise drift to
//! magnitudes where f32 loses the differences). Every log-sum-exp is over M terms: maximum
//! first, then the exps summed in term order, one output per shader invocation; the CPU runs 8
//! outputs in its vector lanes. Storage: alpha[i] as [x_{i-1}][x_i], beta[i] as
//! [x_i][x_{i-1}], so that the 8 outputs of a step read and write contiguous lanes.

use super::simd::{F8, Lanes};
use super::{MAX_M, Points, ternary_residual2, ternary_root, write_message};
use crate::bp::types::BpParams;
use crate::crf::{Blocks, MAX_FACTORS_PER_VAR, NO_BLOCK, NO_SLOT};
use crate::fastmath::{exp_fused as exp, ln};
use rayon::prelude::*;

/// Log-sum-exps of 8 outputs at once: `x[k][l]` is term k of output l (overwritten). Each
/// output's maximum first, then its exps summed in term order, as one shader invocation sums
/// one output; the 8 outputs are the CPU's vector lanes. Exps are taken in place and summed
/// after, so that both loops vectorise.
#[inline(always)]
fn lse_x8(x: &mut [[f32; 8]]) -> [f32; 8] {
    let mut mx = [-3.0e38f32; 8];
    for row in x.iter() {
        for l in 0..8 {
            mx[l] = if row[l] > mx[l] { row[l] } else { mx[l] };
        }
    }
    for row in x.iter_mut() {
        for l in 0..8 {
            row[l] = exp(row[l] - mx[l]);
        }
    }
    let mut acc = [0.0f32; 8];
    for row in x.iter() {
        for l in 0..8 {
            acc[l] += row[l];
        }
    }
    std::array::from_fn(|l| mx[l] + ln(acc[l]))
}

fn shift_to_max_zero(x: &mut [f32]) {
    let top = super::temporal::max_of(x);
    for v in x {
        *v -= top;
    }
}

/// The log factor of 8 triples (prev q, mid s, next n): -coef r^power.
#[inline(always)]
fn log_factor<V: F8, const P1: bool>(q: [V; 3], s: [V; 3], n: [V; 3], neg_coef: V) -> V {
    neg_coef.mul(ternary_root::<V, P1>(ternary_residual2(q, s, n)))
}

/// `lse_x8` of terms already in lanes: the maximum, then the exps summed in term order.
#[inline(always)]
fn lse_terms<V: F8>(x: &[V]) -> V {
    let mut mx = V::splat(-3.0e38);
    for &t in x {
        mx = t.max(mx);
    }
    let mut acc = V::splat(0.0);
    for &t in x {
        acc = acc.add(t.sub(mx).exp_fused());
    }
    mx.add(acc.ln())
}

/// alpha[i+1] from alpha[i] through factor i: `out[b][c]` from `cur[a][b]`, 8 values of c at
/// a time (the lanes), each a log-sum-exp over a in term order.
#[inline(always)]
fn forward<V: F8, const P1: bool>(p: &Points, m: usize, coef: f32, cur: &[f32], phi_next: &[f32], out: &mut [f32]) {
    for c0 in (0..m).step_by(8) {
        forward_lanes::<V, P1>(p, m, coef, cur, phi_next, out, c0);
    }
    shift_to_max_zero(out);
}

/// `forward`'s outputs c0..c0 + 8 of every b, unshifted.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_lanes<V: F8, const P1: bool>(p: &Points, m: usize, coef: f32, cur: &[f32], phi_next: &[f32], out: &mut [f32], c0: usize) {
    let neg_coef = V::splat(-coef);
    let mut x = [V::splat(0.0); MAX_M];
    let n = p.load::<V>(2, c0);
    for b in 0..m {
        let s = p.splat::<V>(1, b);
        for (a, t) in x[..m].iter_mut().enumerate() {
            *t = V::splat(cur[a * m + b]).add(log_factor::<V, P1>(p.splat::<V>(0, a), s, n, neg_coef));
        }
        V::load(&phi_next[c0..]).add(lse_terms(&x[..m])).store(&mut out[b * m + c0..]);
    }
}

/// `split_p2` takes an output through the product only where B spans at most this many nats
/// over the summed states for it and the seven others of its lanes: then the largest scaled
/// term of each of their sums is at least e^-60 and no sum can underflow. Outputs far from the
/// cloud, wide clouds (hidden joints) and sharper factors take the direct step.
const MAX_SPLIT_SPREAD: f32 = 60.0;

/// `forward` and `backward` for power 2, as a matrix product. With s the mid points, k the
/// summed role's states and o the output role's, log f = -coef |s_b - (p_k + p_o) / 2|^2 is
/// A[b][k] + B[k][o] + C[b][o] with A = -coef/4 |p_k|^2 + coef s_b.p_k, B = -coef/2 p_k.p_o and
/// C = -coef |s_b - p_o/2|^2, so out[b][o] = extra[o] + C[b][o] + ln sum_k e^(w[b][k] +
/// A[b][k]) e^B[k][o]: with each row of the first and each column of the second scaled by its
/// maximum, M^3 multiply-adds and 2 M^2 exps instead of M^3 exps. w[b][k] = per_k[k] + msg[k][b]:
/// forward's 0 + alpha[k][b], backward's phi_next[k] + beta[k][b]. Each 8 outputs (the direct
/// step's lanes) where B spans more than `MAX_SPLIT_SPREAD` over the summed states are taken
/// directly instead. Returns how many such eights there were; all of them: nothing written.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn split_p2<V: F8, const FORWARD: bool>(p: &Points, m: usize, coef: f32, msg: &[f32], per_k: &[f32], extra: &[f32], out: &mut [f32]) -> usize {
    let (summed, outer) = if FORWARD { (0, 2) } else { (2, 0) };
    // Every O(M^2) part runs over 8 states at a time, each lane the scalar expression it
    // replaces in its order of operations (fused where that was), so the same bits: as scalar
    // loops (a log per output, dot products per term) they cost more than the M^3 product.
    let mut kb = vec![0.0f32; m * m];
    let (mut colmax, mut colmin) = ([-3.0e38f32; MAX_M], [3.0e38f32; MAX_M]);
    let half_coef = V::splat(-0.5 * coef);
    for (k, row) in kb.chunks_exact_mut(m).enumerate() {
        let pk = p.splat::<V>(summed, k);
        for o in (0..m).step_by(8) {
            let v = half_coef.mul(dot8(pk, p.load::<V>(outer, o)));
            v.store(&mut row[o..]);
            v.max(V::load(&colmax[o..])).store(&mut colmax[o..]);
            v.min(V::load(&colmin[o..])).store(&mut colmin[o..]);
        }
    }
    // Eight outputs at a time (the direct step's lanes): those whose B spans too much are
    // taken directly, after the product; where all are, the whole step.
    let mut direct = [false; MAX_M / 8];
    for (g, d) in direct[..m / 8].iter_mut().enumerate() {
        *d = (8 * g..8 * g + 8).any(|o| colmax[o] - colmin[o] > MAX_SPLIT_SPREAD);
    }
    let groups = direct[..m / 8].iter().filter(|&&d| d).count();
    if groups == m / 8 {
        return groups;
    }
    for row in kb.chunks_exact_mut(m) {
        for o0 in (0..m).step_by(8) {
            V::load(&row[o0..]).sub(V::load(&colmax[o0..])).exp_fused().store(&mut row[o0..]);
        }
    }
    // A's first part, -coef/4 |p_k|^2, does not depend on b; the output points halved.
    let (mut self_k, mut half_o) = ([0.0f32; MAX_M], [[0.0f32; MAX_M]; 3]);
    for k in (0..m).step_by(8) {
        let pk = p.load::<V>(summed, k);
        V::splat(-0.25 * coef).mul(dot8(pk, pk)).store(&mut self_k[k..]);
        let po = p.load::<V>(outer, k);
        for c in 0..3 {
            V::splat(0.5).mul(po[c]).store(&mut half_o[c][k..]);
        }
    }
    let mut u = [0.0f32; MAX_M];
    let mut acc = [0.0f32; MAX_M];
    for b in 0..m {
        let sb = p.splat::<V>(1, b);
        for k in 0..m {
            u[k] = per_k[k] + msg[k * m + b];
        }
        let mut top8 = V::splat(-3.0e38);
        for k in (0..m).step_by(8) {
            let v = V::load(&u[k..]).add(V::load(&self_k[k..]).add(V::splat(coef).mul(dot8(sb, p.load::<V>(summed, k)))));
            v.store(&mut u[k..]);
            top8 = v.max(top8);
        }
        let top = top8.lane_max();
        for k0 in (0..m).step_by(8) {
            V::load(&u[k0..]).sub(V::splat(top)).exp_fused().store(&mut u[k0..]);
        }
        product_row::<V>(&kb, &u, m, &mut acc);
        let top = V::splat(top);
        for o in (0..m).step_by(8) {
            let e = [sb[0].sub(V::load(&half_o[0][o..])), sb[1].sub(V::load(&half_o[1][o..])), sb[2].sub(V::load(&half_o[2][o..]))];
            let cc = V::splat(-coef).mul(e[0].mul_add(e[0], e[1].mul_add(e[1], e[2].mul(e[2]))));
            let sum = cc.add(top.add(V::load(&colmax[o..]))).add(V::load(&acc[o..]).ln());
            V::load(&extra[o..]).add(sum).store(&mut out[b * m + o..]);
        }
    }
    for g in (0..m / 8).filter(|&g| direct[g]) {
        if FORWARD {
            forward_lanes::<V, false>(p, m, coef, msg, extra, out, 8 * g);
        } else {
            backward_lanes::<V, false>(p, m, coef, msg, per_k, out, 8 * g);
        }
    }
    shift_to_max_zero(out);
    groups
}

/// acc[o] = sum_k u[k] kb[k][o], 64 outputs at a time in eight registers, over every k (the
/// same sums, in the same order, as one output at a time; a store per multiply-add was the
/// loop's cost).
#[inline(always)]
fn product_row<V: F8>(kb: &[f32], u: &[f32], m: usize, acc: &mut [f32]) {
    for o0 in (0..m).step_by(64) {
        if m - o0 >= 64 {
            let mut a8 = [V::splat(0.0); 8];
            for (k, row) in kb.chunks_exact(m).enumerate() {
                let uk = V::splat(u[k]);
                for (v, x) in a8.iter_mut().enumerate() {
                    *x = uk.mul_add(V::load(&row[o0 + 8 * v..]), *x);
                }
            }
            for (v, x) in a8.iter().enumerate() {
                x.store(&mut acc[o0 + 8 * v..]);
            }
        } else {
            acc[o0..m].fill(0.0);
            for (k, row) in kb.chunks_exact(m).enumerate() {
                let uk = V::splat(u[k]);
                for c0 in (o0..m).step_by(8) {
                    uk.mul_add(V::load(&row[c0..]), V::load(&acc[c0..])).store(&mut acc[c0..]);
                }
            }
        }
    }
}

/// a . b per lane, x x' + (y y' + z z'), fused as the scalar products were.
#[inline(always)]
fn dot8<V: F8>(a: [V; 3], b: [V; 3]) -> V {
    a[0].mul_add(b[0], a[1].mul_add(b[1], a[2].mul(b[2])))
}

/// `forward` for power 2 (`split_p2`, summing over prev a, out[b][c]), else direct.
#[inline(always)]
fn forward_p2<V: F8>(p: &Points, m: usize, coef: f32, cur: &[f32], phi_next: &[f32], out: &mut [f32]) {
    if split_p2::<V, true>(p, m, coef, cur, &[0.0; MAX_M][..m], phi_next, out) == m / 8 {
        forward::<V, false>(p, m, coef, cur, phi_next, out);
    }
}

/// `backward` for power 2 (`split_p2`, summing over next c, out[b][a]), else direct.
#[inline(always)]
fn backward_p2<V: F8>(p: &Points, m: usize, coef: f32, next: &[f32], phi_next: &[f32], out: &mut [f32]) {
    if split_p2::<V, false>(p, m, coef, next, phi_next, &[0.0; MAX_M][..m], out) == m / 8 {
        backward::<V, false>(p, m, coef, next, phi_next, out);
    }
}

/// beta[i] from beta[i+1] through factor i: `out[b][a]` from `next[c][b]`, 8 values of a at a
/// time (the lanes), each a log-sum-exp over c in term order.
#[inline(always)]
fn backward<V: F8, const P1: bool>(p: &Points, m: usize, coef: f32, next: &[f32], phi_next: &[f32], out: &mut [f32]) {
    for a0 in (0..m).step_by(8) {
        backward_lanes::<V, P1>(p, m, coef, next, phi_next, out, a0);
    }
    shift_to_max_zero(out);
}

/// `backward`'s outputs a0..a0 + 8 of every b, unshifted.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_lanes<V: F8, const P1: bool>(p: &Points, m: usize, coef: f32, next: &[f32], phi_next: &[f32], out: &mut [f32], a0: usize) {
    let neg_coef = V::splat(-coef);
    let mut x = [V::splat(0.0); MAX_M];
    let q = p.load::<V>(0, a0);
    for b in 0..m {
        let s = p.splat::<V>(1, b);
        for (c, t) in x[..m].iter_mut().enumerate() {
            *t = log_factor::<V, P1>(q, s, p.splat::<V>(2, c), neg_coef).add(V::splat(phi_next[c])).add(V::splat(next[c * m + b]));
        }
        lse_terms(&x[..m]).store(&mut out[b * m + a0..]);
    }
}

/// Marginal of the later (`LATER`) or earlier member of a pair from its alpha ([earlier][later])
/// and beta ([later][earlier]). Inlined into `block` like the rest, so that it runs with AVX2
/// and FMA where `block_avx2` does (as a function of its own it was 5% of the built-in scene,
/// in scalar `fmaf` calls).
#[inline(always)]
fn marginal<const LATER: bool>(m: usize, alpha: &[f32], beta: &[f32], out: &mut [f32]) {
    let mut x = [[0.0f32; 8]; MAX_M];
    for s0 in (0..m).step_by(8) {
        for (o, row) in x[..m].iter_mut().enumerate() {
            for l in 0..8 {
                let s = s0 + l;
                row[l] = if LATER { alpha[o * m + s] + beta[s * m + o] } else { alpha[s * m + o] + beta[o * m + s] };
            }
        }
        out[s0..s0 + 8].copy_from_slice(&lse_x8(&mut x[..m]));
    }
}

/// What a block reads besides its hypotheses: the data term, each variable's incoming slots
/// and the messages (only the collision slots, `params.slot_base` on, and its own old ones).
#[derive(Clone, Copy)]
struct Evidence<'a> {
    unary: &'a [f32],
    incoming: &'a [[u32; MAX_FACTORS_PER_VAR]],
    messages: &'a [f32],
}

/// What a block sends: messages to the variables it owns (`owned * M`), and the separator
/// messages on its border pairs (M^2 each, empty without that neighbour).
struct Sent {
    messages: Vec<f32>,
    to_right: Vec<f32>,
    to_left: Vec<f32>,
}

/// One block, `seps_in` giving the separator messages its neighbours sent last time:
/// `(from the left, from the right)`, None at a chain's end.
#[inline(always)]
fn block<V: F8, const P1: bool>(params: &BpParams, vars: &[[u32; 2]], owned: usize, seps_in: (Option<&[f32]>, Option<&[f32]>), positions: &[[f32; 4]], evidence: Evidence) -> Sent {
    let (m, n, coef) = (params.m as usize, vars.len(), params.coef);
    let mm = m * m;
    let messages = evidence.messages;
    let mut phi = vec![0.0f32; n * m];
    for (i, &[v, _]) in vars.iter().enumerate() {
        let v = v as usize;
        let row = &mut phi[i * m..(i + 1) * m];
        for k in 0..m {
            let mut x = evidence.unary[v * m + k];
            for &s in &evidence.incoming[v] {
                if s != NO_SLOT && s >= params.slot_base {
                    x += messages[s as usize * m + k];
                }
            }
            row[k] = x;
        }
        shift_to_max_zero(row);
    }
    let pts = |i: usize| Points::of(positions, m, [vars[i - 1][0] as usize, vars[i][0] as usize, vars[i + 1][0] as usize]);
    // alpha[i] for i = 1 .. n-1 at (i - 1) * mm.
    let mut alpha = vec![0.0f32; (n - 1) * mm];
    for a in 0..m {
        for b in 0..m {
            let x = phi[a] + phi[m + b];
            alpha[a * m + b] = match seps_in.0 {
                Some(sep) => x + sep[a * m + b],
                None => x,
            };
        }
    }
    shift_to_max_zero(&mut alpha[..mm]);
    for i in 1..n - 1 {
        let (done, rest) = alpha.split_at_mut(i * mm);
        if P1 {
            forward::<V, P1>(&pts(i), m, coef, &done[(i - 1) * mm..], &phi[(i + 1) * m..(i + 2) * m], &mut rest[..mm]);
        } else {
            forward_p2::<V>(&pts(i), m, coef, &done[(i - 1) * mm..], &phi[(i + 1) * m..(i + 2) * m], &mut rest[..mm]);
        }
    }
    let mut marg = vec![0.0f32; n * m];
    let mut beta = match seps_in.1 {
        Some(sep) => sep.to_vec(),
        None => vec![0.0f32; mm],
    };
    let mut beta_prev = vec![0.0f32; mm];
    if n - 1 < owned {
        marginal::<true>(m, &alpha[(n - 2) * mm..], &beta, &mut marg[(n - 1) * m..]);
    }
    for i in (1..n - 1).rev() {
        if P1 {
            backward::<V, P1>(&pts(i), m, coef, &beta, &phi[(i + 1) * m..(i + 2) * m], &mut beta_prev);
        } else {
            backward_p2::<V>(&pts(i), m, coef, &beta, &phi[(i + 1) * m..(i + 2) * m], &mut beta_prev);
        }
        std::mem::swap(&mut beta, &mut beta_prev);
        if i < owned {
            marginal::<true>(m, &alpha[(i - 1) * mm..i * mm], &beta, &mut marg[i * m..(i + 1) * m]);
        }
    }
    marginal::<false>(m, &alpha[..mm], &beta, &mut marg[..m]);
    let mut out = vec![0.0f32; owned * m];
    for (i, &[_, s]) in vars[..owned].iter().enumerate() {
        let s = s as usize;
        let raw: Vec<f32> = (0..m).map(|k| marg[i * m + k] - phi[i * m + k]).collect();
        let msg = &mut out[i * m..(i + 1) * m];
        msg.copy_from_slice(&messages[s * m..(s + 1) * m]);
        write_message(&raw, msg, params.damping);
    }
    // To the right: the last pair's alpha without the pair's own evidence (the right block
    // adds its current phi); to the left: beta of the first pair, which holds none of it.
    let mut to_right = Vec::new();
    if owned < n {
        to_right = alpha[(n - 2) * mm..].to_vec();
        for a in 0..m {
            for b in 0..m {
                to_right[a * m + b] = (to_right[a * m + b] - phi[(n - 2) * m + a]) - phi[(n - 1) * m + b];
            }
        }
        shift_to_max_zero(&mut to_right);
    }
    let to_left = if seps_in.0.is_some() { beta } else { Vec::new() };
    Sent { messages: out, to_right, to_left }
}

type BlockFn = fn(&BpParams, &[[u32; 2]], usize, (Option<&[f32]>, Option<&[f32]>), &[[f32; 4]], Evidence) -> Sent;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn block_avx2<const P1: bool>(params: &BpParams, vars: &[[u32; 2]], owned: usize, seps_in: (Option<&[f32]>, Option<&[f32]>), positions: &[[f32; 4]], evidence: Evidence) -> Sent {
    block::<super::simd::Avx2, P1>(params, vars, owned, seps_in, positions, evidence)
}

fn block_fn(power: u32) -> BlockFn {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports AVX2 and FMA (checked above); both lane kinds compute the
        // same operations (`simd.rs`).
        return if power == 1 { |p, v, o, s, x, e| unsafe { block_avx2::<true>(p, v, o, s, x, e) } } else { |p, v, o, s, x, e| unsafe { block_avx2::<false>(p, v, o, s, x, e) } };
    }
    if power == 1 { block::<Lanes, true> } else { block::<Lanes, false> }
}

/// Offset of a separator message in the separator buffer: [parity][block][0: to the right, 1:
/// to the left], M^2 floats each.
fn separator_offset(params: &BpParams, parity: u32, block: u32, dir: u32) -> usize {
    (((parity * params.total + block) * 2 + dir) as usize) * (params.m * params.m) as usize
}

/// Bindings in `@binding` order: params, block_table (the blocks then their variables, in one
/// buffer on the GPU), positions, unary, incoming, messages, separators (the shader's
/// chain_scratch is each task's own memory here). Separators are read from half
/// `params.parity` and written to the other.
pub fn chain(params: &BpParams, block_table: &Blocks, positions: &[[f32; 4]], unary: &[f32], incoming: &[[u32; MAX_FACTORS_PER_VAR]], messages: &mut [f32], separators: &mut [f32]) {
    let (blocks, vars) = (&block_table.blocks, &block_table.vars);
    let m = params.m as usize;
    let mm = m * m;
    let (start, count) = (params.start as usize, params.count as usize);
    let (read, write) = (params.parity, 1 - params.parity);
    let run = block_fn(params.power);
    let seps: &[f32] = separators;
    let evidence = Evidence { unary, incoming, messages };
    let sent: Vec<Sent> = (start..start + count)
        .into_par_iter()
        .map(|id| {
            let [first, n, left, right] = blocks[id];
            let vars = &vars[first as usize..(first + n) as usize];
            let owned = if right == NO_BLOCK { n as usize } else { n as usize - 2 };
            let sep = |from: u32, dir: u32| (from != NO_BLOCK).then(|| &seps[separator_offset(params, read, from, dir)..][..mm]);
            run(params, vars, owned, (sep(left, 0), sep(right, 1)), positions, evidence)
        })
        .collect();
    for (id, s) in (start..start + count).zip(sent) {
        let [first, n, left, right] = blocks[id];
        for (i, &[_, slot]) in vars[first as usize..(first + n) as usize].iter().take(s.messages.len() / m).enumerate() {
            messages[slot as usize * m..][..m].copy_from_slice(&s.messages[i * m..(i + 1) * m]);
        }
        if right != NO_BLOCK {
            separators[separator_offset(params, write, id as u32, 0)..][..mm].copy_from_slice(&s.to_right);
        }
        if left != NO_BLOCK {
            separators[separator_offset(params, write, id as u32, 1)..][..mm].copy_from_slice(&s.to_left);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bp::cpu::simd::Kernel;

    /// One forward and one backward step on random points, both powers.
    struct Steps<'a> {
        points: &'a Points,
        m: usize,
        cur: &'a [f32],
        phi: &'a [f32],
    }

    impl Kernel for Steps<'_> {
        type Out = Vec<f32>;
        #[inline(always)]
        fn run<V: F8>(self) -> Vec<f32> {
            let (m, mm) = (self.m, self.m * self.m);
            let mut out = vec![0.0f32; 6 * mm];
            let (f1, rest) = out.split_at_mut(mm);
            let (f2, rest) = rest.split_at_mut(mm);
            let (b1, rest) = rest.split_at_mut(mm);
            let (b2, rest) = rest.split_at_mut(mm);
            let (f3, b3) = rest.split_at_mut(mm);
            forward::<V, true>(self.points, m, 1250.0, self.cur, self.phi, f1);
            forward::<V, false>(self.points, m, 1250.0, self.cur, self.phi, f2);
            backward::<V, true>(self.points, m, 1250.0, self.cur, self.phi, b1);
            backward::<V, false>(self.points, m, 1250.0, self.cur, self.phi, b2);
            forward_p2::<V>(self.points, m, 1250.0, self.cur, self.phi, f3);
            backward_p2::<V>(self.points, m, 1250.0, self.cur, self.phi, b3);
            out
        }
    }

    /// The matrix-product steps (`split_p2`) agree with the direct ones for power 2 within
    /// f32's rounding of sums of a few hundred nats (messages spanning 300 nats, 20 cm outliers);
    /// a cloud of a metre or a sharp factor, where B spans more than `MAX_SPLIT_SPREAD`, is left
    /// to the direct step, and one next hypothesis 1.5 m out takes its eight outputs there.
    #[test]
    fn matrix_product_steps_match_the_direct_ones() {
        let m = 64;
        for (seed, spread, coef, far_next, direct_groups) in [(3u64, 0.05f64, 200.0f32, false, 0), (7, 0.1, 200.0, false, 0), (3, 0.05, 200.0, true, 1), (5, 0.5, 200.0, false, m / 8), (9, 0.03, 1250.0, false, m / 8)] {
            let mut rng = crate::rng::Stream::new(seed, &[]);
            let mut positions: Vec<[f32; 4]> = (0..3 * m)
                .map(|k| {
                    let sd = if k % 4 == 3 { 0.2 } else { spread };
                    [(rng.normal() * sd + 1.0) as f32, (rng.normal() * sd) as f32, (rng.normal() * sd + 0.9) as f32, 0.0]
                })
                .collect();
            if far_next {
                positions[2 * m + 13][0] += 1.5;
            }
            let points = Points::of(&positions, m, [0, 1, 2]);
            let cur: Vec<f32> = (0..m * m).map(|_| (rng.uniform() * -300.0) as f32).collect();
            let phi: Vec<f32> = (0..m).map(|_| (rng.normal() * 5.0) as f32).collect();
            let (mut direct, mut split) = (vec![0.0f32; m * m], vec![0.0f32; m * m]);
            assert_eq!(split_p2::<Lanes, true>(&points, m, coef, &cur, &[0.0; 64], &phi, &mut split), direct_groups, "seed {seed}, far next {far_next}");
            for step in 0..2 {
                if step == 0 {
                    forward::<Lanes, false>(&points, m, coef, &cur, &phi, &mut direct);
                    forward_p2::<Lanes>(&points, m, coef, &cur, &phi, &mut split);
                } else {
                    backward::<Lanes, false>(&points, m, coef, &cur, &phi, &mut direct);
                    backward_p2::<Lanes>(&points, m, coef, &cur, &phi, &mut split);
                }
                let worst = direct.iter().zip(&split).map(|(a, b)| (a - b).abs() / a.abs().max(1.0)).fold(0.0f32, f32::max);
                assert!(worst < 2e-5, "seed {seed}, step {step}: relative difference {worst}");
            }
        }
    }

    /// The portable lanes and the AVX2 register give the same alpha and beta, bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn both_lane_kinds_give_the_same_bits() {
        use crate::bp::cpu::simd::{avx2_for_test, run_avx2};
        if !avx2_for_test() {
            return;
        }
        let m = 24;
        let mut rng = crate::rng::Stream::new(11, &[]);
        let positions: Vec<[f32; 4]> = (0..3 * m).map(|_| [(rng.normal() * 0.05 + 1.0) as f32, (rng.normal() * 0.05) as f32, (rng.normal() * 0.05 + 0.9) as f32, 0.0]).collect();
        let points = Points::of(&positions, m, [0, 1, 2]);
        let cur: Vec<f32> = (0..m * m).map(|_| (rng.normal() * 20.0 - 20.0) as f32).collect();
        let phi: Vec<f32> = (0..m).map(|_| (rng.normal() * 5.0) as f32).collect();
        let steps = || Steps { points: &points, m, cur: &cur, phi: &phi };
        assert_eq!(split_p2::<Lanes, true>(&points, m, 1250.0, &cur, &[0.0; 24], &phi, &mut vec![0.0; m * m]), 0, "the matrix-product step is not exercised");
        let portable = steps().run::<Lanes>();
        // SAFETY: AVX2 and FMA are present (checked above).
        let avx2 = unsafe { run_avx2(steps()) };
        assert!(portable.iter().all(|x| x.is_finite()));
        for (k, (x, y)) in portable.iter().zip(&avx2).enumerate() {
            assert_eq!(x.to_bits(), y.to_bits(), "value {k}: {x} vs {y}");
        }
    }
}
