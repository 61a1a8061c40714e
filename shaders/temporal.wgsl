// Messages of the ternary temporal factors (CPU twin: src/bp/cpu/temporal.rs). One workgroup
// per factor: load the three variables' hypotheses and variable-to-factor messages, compute
// the 3M outputs (log-sum-exp over the other two variables, maximum first, exps summed in 8
// lanes), normalise each message (with damping when set), write in place.

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> factors: array<u32>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> beliefs: array<f32>;
@group(0) @binding(4) var<storage, read_write> messages: array<f32>;

fn log_factor(ex: f32, ey: f32, ez: f32) -> f32 {
    let r2 = ex * ex + ey * ey + ez * ez;
    if (params.power == 1u) { return -params.coef * sqrt(r2); }
    return -params.coef * r2;
}

// x(b, c) for target role r, state a: log f + mu_b + mu_c with e = mid - (prev + next) / 2.
// Roles 0 and 1: c runs over `next` (role 2); role 2: c runs over `mid` (role 1). The point
// fixed by (a, b) is hoisted out of the c loop, as in the CPU twin.
fn row_x(r: u32, a: u32, b: u32, c: u32, m: u32, s: vec3<f32>, q: vec3<f32>, h: vec3<f32>, mub: f32) -> f32 {
    if (r == 2u) {
        let k = m + c;
        return log_factor(px[k] - h.x, py[k] - h.y, pz[k] - h.z) + mub + mu[k];
    }
    let k = 2u * m + c;
    return log_factor(s.x - (q.x + px[k]) * 0.5, s.y - (q.y + py[k]) * 0.5, s.z - (q.z + pz[k]) * 0.5) + mub + mu[k];
}

fn entry(r: u32, a: u32, m: u32) -> f32 {
    var mx = -3.0e38;
    var a0 = 0.0; var a1 = 0.0; var a2 = 0.0; var a3 = 0.0;
    var a4 = 0.0; var a5 = 0.0; var a6 = 0.0; var a7 = 0.0;
    for (var phase = 0u; phase < 2u; phase++) {
        for (var b = 0u; b < m; b++) {
            // s = mid, q = prev for roles 0, 1; h = (prev + next) / 2 for role 2.
            var s = vec3<f32>(0.0);
            var q = vec3<f32>(0.0);
            var h = vec3<f32>(0.0);
            var mub: f32;
            if (r == 0u) {
                s = vec3<f32>(px[m + b], py[m + b], pz[m + b]);
                q = vec3<f32>(px[a], py[a], pz[a]);
                mub = mu[m + b];
            } else if (r == 1u) {
                s = vec3<f32>(px[m + a], py[m + a], pz[m + a]);
                q = vec3<f32>(px[b], py[b], pz[b]);
                mub = mu[b];
            } else {
                let n = 2u * m + a;
                h = vec3<f32>((px[b] + px[n]) * 0.5, (py[b] + py[n]) * 0.5, (pz[b] + pz[n]) * 0.5);
                mub = mu[b];
            }
            if (phase == 0u) {
                for (var c = 0u; c < m; c++) {
                    mx = max(mx, row_x(r, a, b, c, m, s, q, h, mub));
                }
            } else {
                for (var c = 0u; c < m; c += 8u) {
                    a0 += fast_exp(row_x(r, a, b, c, m, s, q, h, mub) - mx);
                    a1 += fast_exp(row_x(r, a, b, c + 1u, m, s, q, h, mub) - mx);
                    a2 += fast_exp(row_x(r, a, b, c + 2u, m, s, q, h, mub) - mx);
                    a3 += fast_exp(row_x(r, a, b, c + 3u, m, s, q, h, mub) - mx);
                    a4 += fast_exp(row_x(r, a, b, c + 4u, m, s, q, h, mub) - mx);
                    a5 += fast_exp(row_x(r, a, b, c + 5u, m, s, q, h, mub) - mx);
                    a6 += fast_exp(row_x(r, a, b, c + 6u, m, s, q, h, mub) - mx);
                    a7 += fast_exp(row_x(r, a, b, c + 7u, m, s, q, h, mub) - mx);
                }
            }
        }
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
