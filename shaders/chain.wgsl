// Messages of the temporal blocks, solved exactly by forward-backward on pairs of frames (CPU
// twin, with the recursions written out: src/bp/cpu/chain.rs). One workgroup per block: the
// block's evidence phi, then alpha forward and beta backward over its pairs in the
// workgroup's region of chain_scratch, the M^2 entries of each pair shared among the invocations; each
// owned variable's message is written as soon as its marginal is known, the separator
// messages to the neighbouring blocks at the end, in steps (chain_step) that a dispatch runs
// a bounded number of. Every log-sum-exp is over M terms: maximum
// first, then the exps summed in term order (the twin runs 8 invocations in its vector lanes).
// alpha[i] is stored [x_{i-1}][x_i], beta[i] [x_i][x_{i-1}].

@group(0) @binding(0) var<uniform> params: BpParams;
// params.total blocks of [first var entry, vars, left block, right block], then [var, slot]
// per block variable.
@group(0) @binding(1) var<storage, read> block_table: array<u32>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> unary: array<f32>;
// MAX_FACTORS_PER_VAR message slots per variable, NO_SLOT where unused.
@group(0) @binding(4) var<storage, read> incoming: array<u32>;
@group(0) @binding(5) var<storage, read_write> messages: array<f32>;
// [parity][block][0: to the right, 1: to the left] M^2 each.
@group(0) @binding(6) var<storage, read_write> separators: array<f32>;
// Per workgroup (params.scratch_stride floats): beta ping-pong (2 M^2), alpha[1 .. n-1], phi.
@group(0) @binding(7) var<storage, read_write> chain_scratch: array<f32>;


var<workgroup> red: array<f32, WG>;
var<workgroup> wg_n: u32;
var<workgroup> wg_left: u32;
var<workgroup> wg_right: u32;

// Where variable i of the block whose first entry is `first` starts in the block table
// (`crf::Blocks::table`; `crf::Blocks::table_var` on the CPU).
fn var_entry(first: u32, i: u32) -> u32 {
    return 4u * params.total + 2u * (first + i);
}

fn sep_offset(parity: u32, block: u32, dir: u32) -> u32 {
    return ((parity * params.total + block) * 2u + dir) * params.m * params.m;
}

// The workgroup's maximum of each invocation's `x`; called by every invocation.
fn wg_max(lid: u32, x: f32) -> f32 {
    red[lid] = x;
    workgroupBarrier();
    if (lid == 0u) {
        var t = -3.0e38;
        for (var k = 0u; k < WG; k++) { t = max(t, red[k]); }
        per_role[0] = t;
    }
    workgroupBarrier();
    let t = per_role[0];
    workgroupBarrier();
    return t;
}

// Hypotheses of variables i-1, i, i+1 into px, py, pz (roles 0, 1, 2), relative to variable
// i's first hypothesis.
fn load_factor(first: u32, i: u32, m: u32, lid: u32) {
    workgroupBarrier();
    let o = positions[block_table[var_entry(first, i)] * m];
    for (var k = lid; k < 3u * m; k += WG) {
        let v = block_table[var_entry(first, i - 1u + k / m)];
        let p = positions[v * m + k % m];
        px[k] = p.x - o.x;
        py[k] = p.y - o.y;
        pz[k] = p.z - o.z;
    }
    workgroupBarrier();
}

// alpha[i+1](b, c) before phi and the shift: lse_a alpha[i][a][b] + L(a, b, c).
fn forward_term(cur: u32, a: u32, b: u32, c: u32, m: u32) -> f32 {
    return chain_scratch[cur + a * m + b] + ternary_log_factor(a, b, c, m, params.power, params.coef);
}

// 8 terms per loop iteration, in term order (lavapipe's loop limit: chain_step).
fn forward_lse(cur: u32, b: u32, c: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var a = 0u; a < m; a += 8u) {
        mx = max(mx, forward_term(cur, a, b, c, m));
        mx = max(mx, forward_term(cur, a + 1u, b, c, m));
        mx = max(mx, forward_term(cur, a + 2u, b, c, m));
        mx = max(mx, forward_term(cur, a + 3u, b, c, m));
        mx = max(mx, forward_term(cur, a + 4u, b, c, m));
        mx = max(mx, forward_term(cur, a + 5u, b, c, m));
        mx = max(mx, forward_term(cur, a + 6u, b, c, m));
        mx = max(mx, forward_term(cur, a + 7u, b, c, m));
    }
    var acc = 0.0;
    for (var a = 0u; a < m; a += 8u) {
        acc += fast_exp_fused(forward_term(cur, a, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 1u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 2u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 3u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 4u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 5u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 6u, b, c, m) - mx);
        acc += fast_exp_fused(forward_term(cur, a + 7u, b, c, m) - mx);
    }
    return mx + fast_ln(acc);
}

// beta[i](a, b) before the shift: lse_c L(a, b, c) + phi[i+1](c) + beta[i+1][c][b].
fn backward_term(nxt: u32, phn: u32, a: u32, b: u32, c: u32, m: u32) -> f32 {
    return ternary_log_factor(a, b, c, m, params.power, params.coef) + chain_scratch[phn + c] + chain_scratch[nxt + c * m + b];
}

fn backward_lse(nxt: u32, phn: u32, a: u32, b: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var c = 0u; c < m; c += 8u) {
        mx = max(mx, backward_term(nxt, phn, a, b, c, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 1u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 2u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 3u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 4u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 5u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 6u, m));
        mx = max(mx, backward_term(nxt, phn, a, b, c + 7u, m));
    }
    var acc = 0.0;
    for (var c = 0u; c < m; c += 8u) {
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 1u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 2u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 3u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 4u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 5u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 6u, m) - mx);
        acc += fast_exp_fused(backward_term(nxt, phn, a, b, c + 7u, m) - mx);
    }
    return mx + fast_ln(acc);
}

// A pair member's marginal term (alpha [earlier][later], beta [later][earlier]): the later
// member s with the earlier o, or the earlier s with the later o.
fn marginal_term(al: u32, be: u32, s: u32, o: u32, later: bool, m: u32) -> f32 {
    if (later) { return chain_scratch[al + o * m + s] + chain_scratch[be + s * m + o]; }
    return chain_scratch[al + s * m + o] + chain_scratch[be + o * m + s];
}

fn marginal_lse(al: u32, be: u32, s: u32, later: bool, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var o = 0u; o < m; o += 8u) {
        mx = max(mx, marginal_term(al, be, s, o, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 1u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 2u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 3u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 4u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 5u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 6u, later, m));
        mx = max(mx, marginal_term(al, be, s, o + 7u, later, m));
    }
    var acc = 0.0;
    for (var o = 0u; o < m; o += 8u) {
        acc += fast_exp_fused(marginal_term(al, be, s, o, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 1u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 2u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 3u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 4u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 5u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 6u, later, m) - mx);
        acc += fast_exp_fused(marginal_term(al, be, s, o + 7u, later, m) - mx);
    }
    return mx + fast_ln(acc);
}

// Variable i's message from the marginal of pair (al, be): marginal - phi, normalised (with
// damping), written to its slot. Called by every invocation.
fn send_message(first: u32, i: u32, al: u32, be: u32, later: bool, phi0: u32, m: u32, lid: u32) {
    let slot = block_table[var_entry(first, i) + 1u];
    for (var s = lid; s < m; s += WG) {
        raw[s] = marginal_lse(al, be, s, later, m) - chain_scratch[phi0 + i * m + s];
        old[s] = messages[slot * m + s];
    }
    finish_messages(lid, 1u, m, params.damping);
    for (var s = lid; s < m; s += WG) {
        messages[slot * m + s] = raw[s];
    }
    workgroupBarrier();
}

// One step of block `blk`'s forward-backward (steps 0 .. 2n - 2; the host's GpuEngine::chain): 0
// phi and alpha[1]; i in 1 .. n - 2 alpha[i+1]; n - 1 beta[n-1] and variable n-1's message;
// n - 1 + k (k in 1 .. n - 2) beta[i], i = n - 1 - k, and variable i's message; 2n - 2
// variable 0's message and the separators. Every invocation of the workgroup calls it with the
// same step, and the steps of one block run in order, in one dispatch or several: alpha, beta
// and phi live in chain_scratch. Steps are dispatched in bounded runs because lavapipe ends every
// loop of a shader invocation after 65535 loop iterations in all (docs/DESIGN.md).
fn chain_step(step: u32, blk: u32, n: u32, left: u32, right: u32, first: u32, region: u32, lid: u32) {
    let m = params.m;
    let mm = m * m;
    let beta0 = region;
    let alpha0 = region + 2u * mm;
    let phi0 = region + (n + 1u) * mm;
    var owned = n;
    if (right != NO_BLOCK) { owned = n - 2u; }
    let read = params.parity;
    let write = 1u - params.parity;

    if (step == 0u) {
        // phi: data term + the messages of the factors that are not temporal (collision, limb),
        // one variable per invocation.
        for (var i = lid; i < n; i += WG) {
            let v = block_table[var_entry(first, i)];
            var top = -3.0e38;
            for (var k = 0u; k < m; k++) {
                var x = unary[v * m + k];
                for (var j = 0u; j < MAX_FACTORS_PER_VAR; j++) {
                    let s = incoming[v * MAX_FACTORS_PER_VAR + j];
                    if (s != NO_SLOT && s >= params.slot_base) { x += messages[s * m + k]; }
                }
                chain_scratch[phi0 + i * m + k] = x;
                top = max(top, x);
            }
            for (var k = 0u; k < m; k++) {
                chain_scratch[phi0 + i * m + k] = chain_scratch[phi0 + i * m + k] - top;
            }
        }
        storageBarrier();
        workgroupBarrier();
        // alpha[1] = phi[0] + phi[1] (+ the left neighbour's separator), shifted.
        var lm = -3.0e38;
        for (var o = lid; o < mm; o += WG) {
            let a = o / m;
            let b = o % m;
            var x = chain_scratch[phi0 + a] + chain_scratch[phi0 + m + b];
            if (left != NO_BLOCK) { x = x + separators[sep_offset(read, left, 0u) + o]; }
            chain_scratch[alpha0 + o] = x;
            lm = max(lm, x);
        }
        let t = wg_max(lid, lm);
        for (var o = lid; o < mm; o += WG) { chain_scratch[alpha0 + o] = chain_scratch[alpha0 + o] - t; }
    } else if (step + 1u < n) {
        let i = step;
        load_factor(first, i, m, lid);
        let cur = alpha0 + (i - 1u) * mm;
        let nxt = cur + mm;
        let phn = phi0 + (i + 1u) * m;
        var lm = -3.0e38;
        for (var o = lid; o < mm; o += WG) {
            let x = chain_scratch[phn + o % m] + forward_lse(cur, o / m, o % m, m);
            chain_scratch[nxt + o] = x;
            lm = max(lm, x);
        }
        let t = wg_max(lid, lm);
        for (var o = lid; o < mm; o += WG) { chain_scratch[nxt + o] = chain_scratch[nxt + o] - t; }
    } else if (step + 1u == n) {
        // beta[n-1]: the right neighbour's separator, or 0. beta[i] lives at beta0 + (i % 2) mm.
        let last = beta0 + ((n - 1u) % 2u) * mm;
        for (var o = lid; o < mm; o += WG) {
            var x = 0.0;
            if (right != NO_BLOCK) { x = separators[sep_offset(read, right, 1u) + o]; }
            chain_scratch[last + o] = x;
        }
        storageBarrier();
        workgroupBarrier();
        if (n - 1u < owned) {
            send_message(first, n - 1u, alpha0 + (n - 2u) * mm, last, true, phi0, m, lid);
        }
    } else if (step + 2u < 2u * n) {
        let i = 2u * n - 2u - step;
        load_factor(first, i, m, lid);
        let nxt = beta0 + ((i + 1u) % 2u) * mm;
        let out = beta0 + (i % 2u) * mm;
        let phn = phi0 + (i + 1u) * m;
        var lm = -3.0e38;
        for (var o = lid; o < mm; o += WG) {
            let x = backward_lse(nxt, phn, o % m, o / m, m);
            chain_scratch[out + o] = x;
            lm = max(lm, x);
        }
        let t = wg_max(lid, lm);
        for (var o = lid; o < mm; o += WG) { chain_scratch[out + o] = chain_scratch[out + o] - t; }
        storageBarrier();
        workgroupBarrier();
        if (i < owned) {
            send_message(first, i, alpha0 + (i - 1u) * mm, out, true, phi0, m, lid);
        }
    } else if (step + 2u == 2u * n) {
        let beta1 = beta0 + mm;
        send_message(first, 0u, alpha0, beta1, false, phi0, m, lid);
        // To the right: alpha[n-1] without the shared pair's phi, shifted; to the left: beta[1].
        if (right != NO_BLOCK) {
            let dst = sep_offset(write, blk, 0u);
            let al = alpha0 + (n - 2u) * mm;
            var lm = -3.0e38;
            for (var o = lid; o < mm; o += WG) {
                let x = (chain_scratch[al + o] - chain_scratch[phi0 + (n - 2u) * m + o / m]) - chain_scratch[phi0 + (n - 1u) * m + o % m];
                separators[dst + o] = x;
                lm = max(lm, x);
            }
            let t = wg_max(lid, lm);
            for (var o = lid; o < mm; o += WG) { separators[dst + o] = separators[dst + o] - t; }
        }
        if (left != NO_BLOCK) {
            let dst = sep_offset(write, blk, 1u);
            for (var o = lid; o < mm; o += WG) { separators[dst + o] = chain_scratch[beta1 + o]; }
        }
    }
    storageBarrier();
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let blk = params.start + wid.x;
    if (lid == 0u) {
        wg_n = block_table[4u * blk + 1u];
        wg_left = block_table[4u * blk + 2u];
        wg_right = block_table[4u * blk + 3u];
    }
    // Uniform copies: the steps hold barriers.
    let n = workgroupUniformLoad(&wg_n);
    let left = workgroupUniformLoad(&wg_left);
    let right = workgroupUniformLoad(&wg_right);
    let first = block_table[4u * blk];
    let region = wid.x * params.scratch_stride;
    for (var step = params.step_begin; step < params.step_end; step++) {
        chain_step(step, blk, n, left, right, first, region, lid);
    }
}
