// Messages of the pairwise left/right collision factors, log f = -softplus(k (c - d))
// (CPU twin: src/bp/cpu/collision.rs). One workgroup per factor, same phases as temporal.wgsl.

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> collision_factors: array<u32>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> beliefs: array<f32>;
@group(0) @binding(4) var<storage, read_write> messages: array<f32>;

// x(b) for target role r (0: right, 1: left), state a.
fn term(r: u32, a: u32, b: u32, m: u32) -> f32 {
    var right: u32; var left: u32;
    if (r == 0u) { right = a; left = m + b; } else { right = b; left = m + a; }
    let dx = px[right] - px[left];
    let dy = py[right] - py[left];
    let dz = pz[right] - pz[left];
    let d = sqrt(dx * dx + dy * dy + dz * dz);
    let o = (1u - r) * m + b;
    return -softplus(params.coef * (params.centre - d)) + mu[o];
}

fn entry(r: u32, a: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    for (var b = 0u; b < m; b++) { mx = max(mx, term(r, a, b, m)); }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var b = 0u; b < m; b += 8u) {
        a0 += fast_exp(term(r, a, b, m) - mx);
        a1 += fast_exp(term(r, a, b + 1u, m) - mx);
        a2 += fast_exp(term(r, a, b + 2u, m) - mx);
        a3 += fast_exp(term(r, a, b + 3u, m) - mx);
        a4 += fast_exp(term(r, a, b + 4u, m) - mx);
        a5 += fast_exp(term(r, a, b + 5u, m) - mx);
        a6 += fast_exp(term(r, a, b + 6u, m) - mx);
        a7 += fast_exp(term(r, a, b + 7u, m) - mx);
    }
    return mx + fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7));
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let f = params.start + wid.x;
    let m = params.m;
    let slot0 = params.slot_base + 2u * f;
    // Relative to one hypothesis of the factor: small differences stay precise in f32.
    let o = positions[collision_factors[2u * f + 0u] * m];
    for (var i = lid; i < 2u * m; i += WG) {
        let v = collision_factors[2u * f + i / m];
        let p = positions[v * m + i % m];
        px[i] = p.x - o.x;
        py[i] = p.y - o.y;
        pz[i] = p.z - o.z;
        old[i] = messages[slot0 * m + i];
        mu[i] = beliefs[v * m + i % m] - old[i];
    }
    workgroupBarrier();
    shift_incoming(lid, 2u, m);
    for (var i = lid; i < 2u * m; i += WG) {
        raw[i] = entry(i / m, i % m, m);
    }
    finish_messages(lid, 2u, m, params.damping);
    for (var i = lid; i < 2u * m; i += WG) {
        messages[slot0 * m + i] = raw[i];
    }
}
