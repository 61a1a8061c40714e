// Beliefs = data term + incoming messages (in slot order), normalised; one invocation per
// variable (CPU twin: src/bp/cpu/belief.rs).

@group(0) @binding(0) var<uniform> params: BpParams;
// MAX_FACTORS_PER_VAR message slots per variable, NO_SLOT where unused.
@group(0) @binding(1) var<storage, read> incoming: array<u32>;
@group(0) @binding(2) var<storage, read> unary: array<f32>;
@group(0) @binding(3) var<storage, read> messages: array<f32>;
@group(0) @binding(4) var<storage, read_write> beliefs: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.count) { return; }
    let v = params.start + gid.x;
    let m = params.m;
    var inc: array<u32, MAX_FACTORS_PER_VAR>;
    for (var s = 0u; s < MAX_FACTORS_PER_VAR; s++) { inc[s] = incoming[v * MAX_FACTORS_PER_VAR + s]; }
    var mx = -3.0e38;
    for (var k = 0u; k < m; k++) {
        var x = unary[v * m + k];
        for (var s = 0u; s < MAX_FACTORS_PER_VAR; s++) {
            if (inc[s] != NO_SLOT) { x += messages[inc[s] * m + k]; }
        }
        beliefs[v * m + k] = x;
        mx = max(mx, x);
    }
    var sum = 0.0;
    for (var k = 0u; k < m; k++) { sum += fast_exp(beliefs[v * m + k] - mx); }
    let z = mx + fast_ln(sum);
    for (var k = 0u; k < m; k++) { beliefs[v * m + k] = beliefs[v * m + k] - z; }
}
