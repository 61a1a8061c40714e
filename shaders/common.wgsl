// Shared by every posefuse kernel (prepended to each shader's source, after the constants that
// src/bp/types.rs emits: wgsl_constants): exp and ln from + - * and bit operations, operation
// for operation the same as src/fastmath.rs, and the uniform of the BP dispatches
// (src/bp/types.rs: BpParams).

struct BpParams {
    start: u32,
    count: u32,
    m: u32,
    power: u32,
    coef: f32,
    centre: f32,
    slot_base: u32,
    radius2: f32,
    damping: f32,
    mean_radius2: f32,
    parity: u32,
    total: u32,
    scratch_stride: u32,
    step_begin: u32,
    step_end: u32,
    _pad: u32,
}

fn fast_exp(x: f32) -> f32 {
    let xc = min(max(x, EXP_MIN_ARG), EXP_MAX_ARG);
    let n = floor(xc * LOG2E + 0.5);
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    let r2 = r * r;
    let p = (E0 + E1 * r)
        + r2 * ((E2 + E3 * r)
        + r2 * (E4 + E5 * r));
    let scale = bitcast<f32>(u32(i32(n) + 127) << 23u);
    return select(0.0, p * scale, x >= EXP_MIN_ARG);
}

// fast_exp with its multiply-adds fused (CPU twin: fastmath::exp_fused), for the M^3 kernels
// (temporal.wgsl, chain.wgsl).
fn fast_exp_fused(x: f32) -> f32 {
    let xc = min(max(x, EXP_MIN_ARG), EXP_MAX_ARG);
    let n = floor(fma(xc, LOG2E, 0.5));
    let r = fma(-n, LN2_LO, fma(-n, LN2_HI, xc));
    let r2 = r * r;
    let p = fma(r2, fma(r2, fma(E5, r, E4),
        fma(E3, r, E2)),
        fma(E1, r, E0));
    let scale = bitcast<f32>(u32(i32(n) + 127) << 23u);
    return select(0.0, p * scale, x >= EXP_MIN_ARG);
}

fn fast_ln(x: f32) -> f32 {
    let xc = max(x, SMALLEST_NORMAL);
    let bits = bitcast<u32>(xc);
    var e = f32(i32(bits >> 23u) - 127);
    var m = bitcast<f32>((bits & 0x007fffffu) | 0x3f800000u);
    if (m > SQRT2) {
        m = m * 0.5;
        e = e + 1.0;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = 2.0 * s * (1.0 + s2 * (T3 + s2 * (T5
        + s2 * (T7 + s2 * T9))));
    return e * LN2 + series;
}

// 1 / x for normal positive x (CPU twin and why: fastmath.rs recip).
fn fast_recip(x: f32) -> f32 {
    var r = bitcast<f32>(RECIP_MAGIC - bitcast<u32>(x));
    r = r * (2.0 - x * r);
    r = r * (2.0 - x * r);
    return r * (2.0 - x * r);
}

fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + fast_ln(1.0 + fast_exp(-abs(x)));
}

fn lanes(a0: f32, a1: f32, a2: f32, a3: f32, a4: f32, a5: f32, a6: f32, a7: f32) -> f32 {
    return ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
}

// The factor kernels (temporal.wgsl, collision.wgsl): one workgroup per factor, `roles`
// variables of M states each, role r's state k at index r * M + k. Unused by the other stages.
var<workgroup> px: array<f32, FACTOR_STATES>;
var<workgroup> py: array<f32, FACTOR_STATES>;
var<workgroup> pz: array<f32, FACTOR_STATES>;
// Variable-to-factor messages, the factor's old messages, and its new ones.
var<workgroup> mu: array<f32, FACTOR_STATES>;
var<workgroup> old: array<f32, FACTOR_STATES>;
var<workgroup> raw: array<f32, FACTOR_STATES>;
var<workgroup> per_role: array<f32, 3>;

// The temporal factor's log f for prev state p (role 0), mid j (role 1), next n (role 2) of the
// loaded points: -coef * r^power, r = |mid - (prev + next) / 2|, with fused multiply-adds as its
// CPU twin (bp/cpu/mod.rs: ternary_residual2); (prev + next) * 0.5 is exact, so the fused
// residual equals mid - (prev + next) * 0.5. For temporal.wgsl and chain.wgsl.
fn ternary_log_factor(p: u32, j: u32, n: u32, m: u32, power: u32, coef: f32) -> f32 {
    let jj = m + j;
    let nn = 2u * m + n;
    let ex = fma(-(px[p] + px[nn]), 0.5, px[jj]);
    let ey = fma(-(py[p] + py[nn]), 0.5, py[jj]);
    let ez = fma(-(pz[p] + pz[nn]), 0.5, pz[jj]);
    let r2 = fma(ez, ez, fma(ey, ey, ex * ex));
    if (power == 1u) { return -coef * sqrt(r2); }
    return -coef * r2;
}

// Shift each role's incoming message to a maximum of 0 (the output is normalised): small sums
// where f32 is precise. Called by every invocation of the workgroup.
fn shift_incoming(lid: u32, roles: u32, m: u32) {
    if (lid < roles) {
        var t = -3.0e38;
        for (var k = 0u; k < m; k++) { t = max(t, mu[lid * m + k]); }
        per_role[lid] = t;
    }
    workgroupBarrier();
    for (var i = lid; i < roles * m; i += WG) {
        mu[i] = mu[i] - per_role[i / m];
    }
    workgroupBarrier();
}

// Log-sum-exp of raw[base .. base + m], in index order.
fn lse_raw(base: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var k = 0u; k < m; k++) { mx = max(mx, raw[base + k]); }
    var s = 0.0;
    for (var k = 0u; k < m; k++) { s += fast_exp(raw[base + k] - mx); }
    return mx + fast_ln(s);
}

// raw := each role's message normalised, then with damping d: normalise((1 - d) new + d old).
// Called by every invocation of the workgroup; ends with a barrier.
fn finish_messages(lid: u32, roles: u32, m: u32, damping: f32) {
    workgroupBarrier();
    if (lid < roles) { per_role[lid] = lse_raw(lid * m, m); }
    workgroupBarrier();
    for (var i = lid; i < roles * m; i += WG) {
        raw[i] = raw[i] - per_role[i / m];
    }
    if (damping != 0.0) {
        for (var i = lid; i < roles * m; i += WG) {
            raw[i] = (1.0 - damping) * raw[i] + damping * old[i];
        }
        workgroupBarrier();
        if (lid < roles) { per_role[lid] = lse_raw(lid * m, m); }
        workgroupBarrier();
        for (var i = lid; i < roles * m; i += WG) {
            raw[i] = raw[i] - per_role[i / m];
        }
    }
    workgroupBarrier();
}
