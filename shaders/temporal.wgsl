// Messages of the ternary temporal factors (CPU twin: src/bp/cpu/temporal.rs). One workgroup
// per factor: load the three variables' hypotheses and variable-to-factor messages, compute
// the 3M outputs, normalise each message (with damping when set), write in place.
//
// Every message is a sum over mid of a shared inner sum (prev p, mid j, next n):
//   rho(j, p) = ln sum_n f(p, j, n) e^mu_next[n],  sigma(j, n) = ln sum_p f(p, j, n) e^mu_prev[p];
//   to prev p: ln sum_j e^(rho(j, p) + mu_mid[j]);  to mid j: ln sum_p e^(rho(j, p) + mu_prev[p]);
//   to next n: ln sum_j e^(sigma(j, n) + mu_mid[j]).
// The CPU computes each rho and sigma once per factor; here each output's invocation computes
// the M it needs, with the same operations in the same order (on lavapipe the messages agree
// within a few ulp, the poses byte for byte: tests/gpu.rs).

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> factors: array<u32>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> beliefs: array<f32>;
@group(0) @binding(4) var<storage, read_write> messages: array<f32>;

// One term of an inner sum: along next (rho) with p fixed, or along prev (sigma) with n fixed.
fn inner_term(along_next: bool, j: u32, fixed: u32, k: u32, m: u32) -> f32 {
    if (along_next) { return ternary_log_factor(fixed, j, k, m, params.power, params.coef) + mu[2u * m + k]; }
    return ternary_log_factor(k, j, fixed, m, params.power, params.coef) + mu[k];
}

// rho(j, fixed) or sigma(j, fixed): the maximum first, then the exps summed in 8 lanes.
fn inner_sum(along_next: bool, j: u32, fixed: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var k = 0u; k < m; k++) { mx = max(mx, inner_term(along_next, j, fixed, k, m)); }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var k = 0u; k < m; k += 8u) {
        a0 += fast_exp_fused(inner_term(along_next, j, fixed, k, m) - mx);
        a1 += fast_exp_fused(inner_term(along_next, j, fixed, k + 1u, m) - mx);
        a2 += fast_exp_fused(inner_term(along_next, j, fixed, k + 2u, m) - mx);
        a3 += fast_exp_fused(inner_term(along_next, j, fixed, k + 3u, m) - mx);
        a4 += fast_exp_fused(inner_term(along_next, j, fixed, k + 4u, m) - mx);
        a5 += fast_exp_fused(inner_term(along_next, j, fixed, k + 5u, m) - mx);
        a6 += fast_exp_fused(inner_term(along_next, j, fixed, k + 6u, m) - mx);
        a7 += fast_exp_fused(inner_term(along_next, j, fixed, k + 7u, m) - mx);
    }
    return mx + fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7));
}

// Output (role r, state a): ln sum_i e^(inner_i + mu[base + i]), i over mid (roles 0, 2) or
// prev (role 1), in the CPU's order: the maximum, then 8 lanes.
fn entry(r: u32, a: u32, m: u32) -> f32 {
    var inner: array<f32, MAX_M>;
    for (var i = 0u; i < m; i++) {
        if (r == 0u) { inner[i] = inner_sum(true, i, a, m) + mu[m + i]; }
        else if (r == 1u) { inner[i] = inner_sum(true, a, i, m) + mu[i]; }
        else { inner[i] = inner_sum(false, i, a, m) + mu[m + i]; }
    }
    var mx = -3.0e38;
    for (var i = 0u; i < m; i++) { mx = max(mx, inner[i]); }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var i = 0u; i < m; i += 8u) {
        a0 += fast_exp_fused(inner[i] - mx);
        a1 += fast_exp_fused(inner[i + 1u] - mx);
        a2 += fast_exp_fused(inner[i + 2u] - mx);
        a3 += fast_exp_fused(inner[i + 3u] - mx);
        a4 += fast_exp_fused(inner[i + 4u] - mx);
        a5 += fast_exp_fused(inner[i + 5u] - mx);
        a6 += fast_exp_fused(inner[i + 6u] - mx);
        a7 += fast_exp_fused(inner[i + 7u] - mx);
    }
    return mx + fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7));
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let f = params.start + wid.x;
    let m = params.m;
    let slot0 = params.slot_base + 3u * f;
    // Relative to one hypothesis of the factor: small differences stay precise in f32.
    let o = positions[factors[3u * f + 1u] * m];
    for (var i = lid; i < 3u * m; i += WG) {
        let v = factors[3u * f + i / m];
        let p = positions[v * m + i % m];
        px[i] = p.x - o.x;
        py[i] = p.y - o.y;
        pz[i] = p.z - o.z;
        old[i] = messages[slot0 * m + i];
        mu[i] = beliefs[v * m + i % m] - old[i];
    }
    workgroupBarrier();
    shift_incoming(lid, 3u, m);
    for (var i = lid; i < 3u * m; i += WG) {
        raw[i] = entry(i / m, i % m, m);
    }
    finish_messages(lid, 3u, m, params.damping);
    for (var i = lid; i < 3u * m; i += WG) {
        messages[slot0 * m + i] = raw[i];
    }
}
