// The most likely hypothesis of each variable (ties to the lowest index), and the estimate
// around it: the belief-weighted mean of the hypotheses within mean_radius2 of it and the
// belief mass within radius2 (the confidence);
// one invocation per variable (CPU twin, and why the mean: src/bp/cpu/argmax.rs).

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> beliefs: array<f32>;
@group(0) @binding(3) var<storage, read_write> chosen: array<u32>;
// (x, y, z of the local mean, confidence)
@group(0) @binding(4) var<storage, read_write> estimate: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.count) { return; }
    let v = params.start + gid.x;
    let m = params.m;
    var best = 0u;
    for (var k = 1u; k < m; k++) {
        if (beliefs[v * m + k] > beliefs[v * m + best]) { best = k; }
    }
    let p = positions[v * m + best];
    var conf = 0.0;
    var mass = 0.0;
    var s = vec3<f32>(0.0);
    for (var k = 0u; k < m; k++) {
        let q = positions[v * m + k];
        let dx = q.x - p.x;
        let dy = q.y - p.y;
        let dz = q.z - p.z;
        let d2 = dx * dx + dy * dy + dz * dz;
        if (d2 <= params.mean_radius2) {
            let w = fast_exp(beliefs[v * m + k]);
            mass += w;
            s.x += w * dx;
            s.y += w * dy;
            s.z += w * dz;
            if (d2 <= params.radius2) { conf += w; }
        }
    }
    chosen[v] = best;
    let r = fast_recip(mass);
    estimate[v] = vec4<f32>(p.x + s.x * r, p.y + s.y * r, p.z + s.z * r, conf);
}
