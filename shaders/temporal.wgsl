// Messages of the ternary temporal factors (CPU twin: src/bp/cpu/temporal.rs, where the method
// is explained). One workgroup per factor: load the three variables' hypotheses and
// variable-to-factor messages, compute the 3M outputs, normalise each message (with damping
// when set), write in place.
//
// Every message is a sum over mid of a shared inner sum (prev p, mid j, next n):
//   rho(j, p) = ln sum_n f(p, j, n) e^mu_next[n],  sigma(j, n) = ln sum_p f(p, j, n) e^mu_prev[p];
//   to prev p: ln sum_j e^(rho(j, p) + mu_mid[j]);  to mid j: ln sum_p e^(rho(j, p) + mu_prev[p]);
//   to next n: ln sum_j e^(sigma(j, n) + mu_mid[j]).
// The inner sums are scaled exp-domain sums in base 2, each term's exp shared by a row (rho) and
// a column (sigma); the untrusted ones that can matter are redone as log-sum-exps, in base 2 too.
// They live in the workgroup's region of temporal_scratch, with the same operations in the same order as the
// CPU (on lavapipe the messages agree within 1e-5 as probabilities, 5e-5 with the bench's sharp
// factor: tests/gpu.rs). The maxima over M take 8 terms
// per loop iteration: lavapipe ends an invocation's loops after 65535 iterations in all, and so
// at M = 128 an invocation loops at most about 34,000 times (docs/DESIGN.md).

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> temporal_factors: array<u32>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> beliefs: array<f32>;
@group(0) @binding(4) var<storage, read_write> messages: array<f32>;
// Per workgroup (params.scratch_stride = 6 M^2 floats), each [j][p] or [j][n]: rho, its bound,
// sigma, its bound, the rows' largest log2 f, the columns' weights.
@group(0) @binding(5) var<storage, read_write> temporal_scratch: array<f32>;

// TRUSTED_SUM, UNTRUSTED_BOUND, NEGLIGIBLE_NATS and TRUSTED: the trust bounds of the scaled
// sums, emitted from the CPU's values (src/bp/types.rs).

var<workgroup> e_next: array<f32, MAX_M>;
// Per mid state: the largest row_max + mu_prev (the columns' scale).
var<workgroup> top: array<f32, MAX_M>;
// The largest trusted term of each output, [role][state]: to prev, to mid, to next.
var<workgroup> trusted_top: array<f32, FACTOR_STATES>;

// log2 f = A r^power with A = -coef log2(e): the scaled sums' exps are taken in base 2.
fn log2_scale() -> f32 {
    return -params.coef * LOG2E;
}

// r^power of (p, j, n): ternary_log_factor's residual, without the factor.
fn root(p: u32, j: u32, n: u32) -> f32 {
    return ternary_log_factor(p, j, n, params.m, params.power, -1.0);
}

// 2^y for y <= 0 (or an ulp above), 0 below -125 (CPU twin: fastmath::exp2_nonpositive, which
// rounds by adding 1.5 * 2^23; round() is the same rounding to nearest even).
fn fast_exp2(y: f32) -> f32 {
    let n = round(y);
    let f = y - n;
    let p = fma(fma(fma(fma(fma(X5, f, X4), f,
        X3), f, X2), f, X1), f,
        X0);
    let scale = bitcast<f32>(u32(i32(n) + 127) << 23u);
    return select(0.0, p * scale, y >= EXP2_MIN_ARG);
}

// One term of an inner sum redone exactly, in base 2 as the scaled sums: A r^power +
// mu log2(e), of rho(j, fixed) (along next) or sigma(j, fixed) (along prev).
fn term2(along_next: bool, j: u32, fixed: u32, k: u32, m: u32) -> f32 {
    if (along_next) { return fma(root(fixed, j, k), log2_scale(), mu[2u * m + k] * LOG2E); }
    return fma(root(k, j, fixed), log2_scale(), mu[k] * LOG2E);
}

// rho(j, fixed) or sigma(j, fixed) as a log-sum-exp with its own maximum (the CPU's redo):
// ln sum 2^term2, as max ln 2 + ln(sum), fused.
fn exact_inner_sum(along_next: bool, j: u32, fixed: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var k = 0u; k < m; k += 8u) {
        mx = max(mx, max(max(term2(along_next, j, fixed, k, m), term2(along_next, j, fixed, k + 1u, m)), max(term2(along_next, j, fixed, k + 2u, m), term2(along_next, j, fixed, k + 3u, m))));
        mx = max(mx, max(max(term2(along_next, j, fixed, k + 4u, m), term2(along_next, j, fixed, k + 5u, m)), max(term2(along_next, j, fixed, k + 6u, m), term2(along_next, j, fixed, k + 7u, m))));
    }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var k = 0u; k < m; k += 8u) {
        a0 += fast_exp2(term2(along_next, j, fixed, k, m) - mx);
        a1 += fast_exp2(term2(along_next, j, fixed, k + 1u, m) - mx);
        a2 += fast_exp2(term2(along_next, j, fixed, k + 2u, m) - mx);
        a3 += fast_exp2(term2(along_next, j, fixed, k + 3u, m) - mx);
        a4 += fast_exp2(term2(along_next, j, fixed, k + 4u, m) - mx);
        a5 += fast_exp2(term2(along_next, j, fixed, k + 5u, m) - mx);
        a6 += fast_exp2(term2(along_next, j, fixed, k + 6u, m) - mx);
        a7 += fast_exp2(term2(along_next, j, fixed, k + 7u, m) - mx);
    }
    return fma(mx, LN2, fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7)));
}

// 2^(log2 f - c2): one term of a scaled sum, c2 its row's largest log2 f.
fn scaled_term(p: u32, j: u32, n: u32, c2: f32) -> f32 {
    return fast_exp2(fma(root(p, j, n), log2_scale(), -c2));
}

// acc + (column (j, n)'s term of row p) * (row p's weight).
fn column_term(p: u32, j: u32, n: u32, m: u32, region: u32, acc: f32) -> f32 {
    let r = region + 4u * m * m + j * m + p;
    return fma(scaled_term(p, j, n, temporal_scratch[r]), temporal_scratch[r + m * m], acc);
}

// The scaled row sum rho(j, p): lanes n mod 8, starting at the smallest normal f32. Its scale
// c2, the largest log2 f, is A times the smallest r^power (A < 0), as the CPU takes it.
fn scaled_row(j: u32, p: u32, m: u32, region: u32) {
    let mm = m * m;
    var lo = 3.0e38;
    for (var n = 0u; n < m; n += 8u) {
        lo = min(lo, min(min(root(p, j, n), root(p, j, n + 1u)), min(root(p, j, n + 2u), root(p, j, n + 3u))));
        lo = min(lo, min(min(root(p, j, n + 4u), root(p, j, n + 5u)), min(root(p, j, n + 6u), root(p, j, n + 7u))));
    }
    let c2 = log2_scale() * lo;
    let c = c2 * LN2;
    let t = SMALLEST_NORMAL;
    var a0 = t; var a1 = t; var a2 = t; var a3 = t; var a4 = t; var a5 = t; var a6 = t; var a7 = t;
    for (var n = 0u; n < m; n += 8u) {
        a0 = fma(scaled_term(p, j, n, c2), e_next[n], a0);
        a1 = fma(scaled_term(p, j, n + 1u, c2), e_next[n + 1u], a1);
        a2 = fma(scaled_term(p, j, n + 2u, c2), e_next[n + 2u], a2);
        a3 = fma(scaled_term(p, j, n + 3u, c2), e_next[n + 3u], a3);
        a4 = fma(scaled_term(p, j, n + 4u, c2), e_next[n + 4u], a4);
        a5 = fma(scaled_term(p, j, n + 5u, c2), e_next[n + 5u], a5);
        a6 = fma(scaled_term(p, j, n + 6u, c2), e_next[n + 6u], a6);
        a7 = fma(scaled_term(p, j, n + 7u, c2), e_next[n + 7u], a7);
    }
    let s = lanes(a0, a1, a2, a3, a4, a5, a6, a7);
    let i = region + j * m + p;
    temporal_scratch[i] = c + fast_ln(s);
    temporal_scratch[i + mm] = select(c + UNTRUSTED_BOUND, TRUSTED, s >= TRUSTED_SUM);
    temporal_scratch[i + 4u * mm] = c2;
}

// The scaled column sum sigma(j, n): lanes p mod 8, the same exps as the rows'.
fn scaled_column(j: u32, n: u32, m: u32, region: u32) {
    let mm = m * m;
    let t = SMALLEST_NORMAL;
    var a0 = t; var a1 = t; var a2 = t; var a3 = t; var a4 = t; var a5 = t; var a6 = t; var a7 = t;
    for (var p = 0u; p < m; p += 8u) {
        a0 = column_term(p, j, n, m, region, a0);
        a1 = column_term(p + 1u, j, n, m, region, a1);
        a2 = column_term(p + 2u, j, n, m, region, a2);
        a3 = column_term(p + 3u, j, n, m, region, a3);
        a4 = column_term(p + 4u, j, n, m, region, a4);
        a5 = column_term(p + 5u, j, n, m, region, a5);
        a6 = column_term(p + 6u, j, n, m, region, a6);
        a7 = column_term(p + 7u, j, n, m, region, a7);
    }
    let s = lanes(a0, a1, a2, a3, a4, a5, a6, a7);
    let i = region + 2u * mm + j * m + n;
    temporal_scratch[i] = top[j] + fast_ln(s);
    temporal_scratch[i + mm] = select(top[j] + UNTRUSTED_BOUND, TRUSTED, s >= TRUSTED_SUM);
}

// Largest trusted term of output (role r, state a), over mid (roles 0, 2) or prev (role 1).
fn largest_trusted(r: u32, a: u32, m: u32, region: u32) -> f32 {
    let mm = m * m;
    var mx = -3.0e38;
    for (var k = 0u; k < m; k++) {
        var i = region + k * m + a;
        var u = mu[m + k];
        if (r == 1u) { i = region + a * m + k; u = mu[k]; }
        if (r == 2u) { i = i + 2u * mm; }
        if (temporal_scratch[i + mm] == TRUSTED && temporal_scratch[i] + u > mx) { mx = temporal_scratch[i] + u; }
    }
    return mx;
}

// Output (role r, state a): ln sum_i e^(inner_i + mu[base + i]), i over mid (roles 0, 2) or
// prev (role 1), in the CPU's order: the maximum, then 8 lanes.
fn entry(r: u32, a: u32, m: u32, region: u32) -> f32 {
    let mm = m * m;
    var inner: array<f32, MAX_M>;
    for (var k = 0u; k < m; k++) {
        if (r == 0u) { inner[k] = temporal_scratch[region + k * m + a] + mu[m + k]; }
        else if (r == 1u) { inner[k] = temporal_scratch[region + a * m + k] + mu[k]; }
        else { inner[k] = temporal_scratch[region + 2u * mm + k * m + a] + mu[m + k]; }
    }
    var mx = -3.0e38;
    for (var k = 0u; k < m; k++) { mx = max(mx, inner[k]); }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var k = 0u; k < m; k += 8u) {
        a0 += fast_exp_fused(inner[k] - mx);
        a1 += fast_exp_fused(inner[k + 1u] - mx);
        a2 += fast_exp_fused(inner[k + 2u] - mx);
        a3 += fast_exp_fused(inner[k + 3u] - mx);
        a4 += fast_exp_fused(inner[k + 4u] - mx);
        a5 += fast_exp_fused(inner[k + 5u] - mx);
        a6 += fast_exp_fused(inner[k + 6u] - mx);
        a7 += fast_exp_fused(inner[k + 7u] - mx);
    }
    return mx + fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7));
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let f = params.start + wid.x;
    let m = params.m;
    let mm = m * m;
    let region = wid.x * params.scratch_stride;
    let slot0 = params.slot_base + 3u * f;
    // Relative to one hypothesis of the factor: small differences stay precise in f32.
    let o = positions[temporal_factors[3u * f + 1u] * m];
    for (var i = lid; i < 3u * m; i += WG) {
        let v = temporal_factors[3u * f + i / m];
        let p = positions[v * m + i % m];
        px[i] = p.x - o.x;
        py[i] = p.y - o.y;
        pz[i] = p.z - o.z;
        old[i] = messages[slot0 * m + i];
        mu[i] = beliefs[v * m + i % m] - old[i];
    }
    workgroupBarrier();
    shift_incoming(lid, 3u, m);
    for (var n = lid; n < m; n += WG) { e_next[n] = fast_exp_fused(mu[2u * m + n]); }
    workgroupBarrier();
    for (var i = lid; i < mm; i += WG) { scaled_row(i / m, i % m, m, region); }
    storageBarrier();
    for (var j = lid; j < m; j += WG) {
        var t = -3.0e38;
        for (var p = 0u; p < m; p++) { t = max(t, temporal_scratch[region + 4u * mm + j * m + p] * LN2 + mu[p]); }
        top[j] = t;
    }
    workgroupBarrier();
    for (var i = lid; i < mm; i += WG) {
        let r = region + 4u * mm + i;
        temporal_scratch[r + mm] = fast_exp_fused((temporal_scratch[r] * LN2 + mu[i % m]) - top[i / m]);
    }
    storageBarrier();
    for (var i = lid; i < mm; i += WG) { scaled_column(i / m, i % m, m, region); }
    storageBarrier();
    for (var i = lid; i < 3u * m; i += WG) { trusted_top[i] = largest_trusted(i / m, i % m, m, region); }
    workgroupBarrier();
    // Redo the untrusted sums that can matter (the CPU's Inner::refine).
    for (var i = lid; i < mm; i += WG) {
        let j = i / m;
        let p = i % m;
        let b = temporal_scratch[region + mm + i];
        if (b + mu[p] > trusted_top[m + j] - NEGLIGIBLE_NATS || b + mu[m + j] > trusted_top[p] - NEGLIGIBLE_NATS) {
            temporal_scratch[region + i] = exact_inner_sum(true, j, p, m);
        }
        let bs = temporal_scratch[region + 3u * mm + i];
        if (bs + mu[m + j] > trusted_top[2u * m + p] - NEGLIGIBLE_NATS) {
            temporal_scratch[region + 2u * mm + i] = exact_inner_sum(false, j, p, m);
        }
    }
    storageBarrier();
    for (var i = lid; i < 3u * m; i += WG) {
        raw[i] = entry(i / m, i % m, m, region);
    }
    finish_messages(lid, 3u, m, params.damping);
    for (var i = lid; i < 3u * m; i += WG) {
        messages[slot0 * m + i] = raw[i];
    }
}
