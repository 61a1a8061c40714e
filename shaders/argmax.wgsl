// The most likely hypothesis of each variable (ties to the lowest index) and the belief mass
// within a radius of it; one invocation per variable (CPU twin: src/bp/cpu/argmax.rs).

@group(0) @binding(0) var<uniform> params: BpParams;
@group(0) @binding(1) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> beliefs: array<f32>;
@group(0) @binding(3) var<storage, read_write> chosen: array<u32>;
@group(0) @binding(4) var<storage, read_write> confidence: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.count) { return; }
    let v = params.start + gid.x;
    let m = params.m;
    var best = 0u;
    for (var k = 1u; k < m; k++) {
        if (beliefs[v * m + k] > beliefs[v * m + best]) { best = k; }
    }
    let p = positions[v * m + best];
    var mass = 0.0;
    for (var k = 0u; k < m; k++) {
        let q = positions[v * m + k];
        let dx = q.x - p.x;
        let dy = q.y - p.y;
        let dz = q.z - p.z;
        if (dx * dx + dy * dy + dz * dz <= params.radius2) { mass += fast_exp(beliefs[v * m + k]); }
    }
    chosen[v] = best;
    confidence[v] = mass;
}
