// Messages of the limb factors, log f = -min(coef (d - L)^2 + rise^2, cap) with the bone's
// length L, coef = 1 / (2 sigma^2) and the rise term (an ankle kept below its knee; 0 for other
// bones) and the cap per factor (src/bp/types.rs: LimbBone; CPU twin: src/bp/cpu/limb.rs).
// One workgroup per factor, the phases of collision.wgsl.

struct LimbBone {
    length: f32,
    coef: f32,
    rise_margin: f32,
    cap: f32,
    rise: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> limb_factors: array<u32>;
@group(0) @binding(2) var<storage, read> limb_bones: array<LimbBone>;
@group(0) @binding(3) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> beliefs: array<f32>;
@group(0) @binding(5) var<storage, read_write> messages: array<f32>;

// x(b) for target role r (0: the bone's first joint, 1: its second), state a.
fn term(r: u32, a: u32, b: u32, m: u32, bone: LimbBone) -> f32 {
    var first: u32; var second: u32;
    if (r == 0u) { first = a; second = m + b; } else { first = b; second = m + a; }
    let dx = px[first] - px[second];
    let dy = py[first] - py[second];
    let dz = pz[first] - pz[second];
    let e = sqrt(dx * dx + dy * dy + dz * dz) - bone.length;
    let rise = max(0.0, bone.rise_margin - (dx * bone.rise.x + dy * bone.rise.y + dz * bone.rise.z));
    let o = (1u - r) * m + b;
    return -min(bone.coef * (e * e) + rise * rise, bone.cap) + mu[o];
}

fn entry(r: u32, a: u32, m: u32, bone: LimbBone) -> f32 {
    var mx = -3.0e38;
    for (var b = 0u; b < m; b++) { mx = max(mx, term(r, a, b, m, bone)); }
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var b = 0u; b < m; b += 8u) {
        a0 += fast_exp(term(r, a, b, m, bone) - mx);
        a1 += fast_exp(term(r, a, b + 1u, m, bone) - mx);
        a2 += fast_exp(term(r, a, b + 2u, m, bone) - mx);
        a3 += fast_exp(term(r, a, b + 3u, m, bone) - mx);
        a4 += fast_exp(term(r, a, b + 4u, m, bone) - mx);
        a5 += fast_exp(term(r, a, b + 5u, m, bone) - mx);
        a6 += fast_exp(term(r, a, b + 6u, m, bone) - mx);
        a7 += fast_exp(term(r, a, b + 7u, m, bone) - mx);
    }
    return mx + fast_ln(lanes(a0, a1, a2, a3, a4, a5, a6, a7));
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let f = params.start + wid.x;
    let m = params.m;
    let slot0 = params.slot_base + 2u * f;
    let bone = limb_bones[f];
    // Relative to one hypothesis of the factor: small differences stay precise in f32.
    let o = positions[limb_factors[2u * f + 0u] * m];
    for (var i = lid; i < 2u * m; i += WG) {
        let v = limb_factors[2u * f + i / m];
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
        raw[i] = entry(i / m, i % m, m, bone);
    }
    finish_messages(lid, 2u, m, params.damping);
    for (var i = lid; i < 2u * m; i += WG) {
        messages[slot0 * m + i] = raw[i];
    }
}
