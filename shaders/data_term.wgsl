// The data term (CPU twin: src/bp/cpu/data_term.rs): project every hypothesis into the heat
// map of every camera that saw the joint (joint_cams), sample bilinearly (0 outside), average
// over those cameras, floor, take the log (the floor where no camera saw it). One invocation
// per (variable, hypothesis).

struct DataParams {
    var_start: u32,
    var_count: u32,
    m: u32,
    joints: u32,
    chunk_first_frame: u32,
    frame_stride: u32,
    floor: f32,
    cameras: u32,
}

struct Camera {
    rt0: vec4<f32>,
    rt1: vec4<f32>,
    rt2: vec4<f32>,
    intrinsics: vec4<f32>,
    dist: vec4<f32>,
    dist_k3_r2max: vec4<f32>,
}

struct MapInfo {
    width: u32,
    height: u32,
    inv_scale: f32,
    offset: u32,
    cells: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}


@group(0) @binding(0) var<uniform> params: DataParams;
@group(0) @binding(1) var<storage, read> cameras: array<Camera>;
@group(0) @binding(2) var<storage, read> maps: array<MapInfo>;
// The frame of each person-frame, and per variable the cameras that count (bit c: camera c).
@group(0) @binding(3) var<storage, read> pf_frames: array<u32>;
@group(0) @binding(4) var<storage, read> joint_cams: array<u32>;
@group(0) @binding(5) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> heat: array<f32>;
@group(0) @binding(7) var<storage, read_write> unary: array<f32>;


fn tap(base: u32, w: u32, h: u32, x: i32, y: i32) -> f32 {
    if (x < 0 || y < 0 || x >= i32(w) || y >= i32(h)) { return 0.0; }
    return heat[base + u32(y) * w + u32(x)];
}

fn sample_map(base: u32, mi: MapInfo, u: f32, v: f32) -> f32 {
    let x = u * mi.inv_scale - 0.5;
    let y = v * mi.inv_scale - 0.5;
    // Far outside: 0, before any integer conversion.
    if (!(x > -2.0 && y > -2.0 && x < f32(mi.width) + 1.0 && y < f32(mi.height) + 1.0)) { return 0.0; }
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    let xi = i32(x0);
    let yi = i32(y0);
    let top = (1.0 - fx) * tap(base, mi.width, mi.height, xi, yi) + fx * tap(base, mi.width, mi.height, xi + 1, yi);
    let bottom = (1.0 - fx) * tap(base, mi.width, mi.height, xi, yi + 1) + fx * tap(base, mi.width, mi.height, xi + 1, yi + 1);
    return (1.0 - fy) * top + fy * bottom;
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let m = params.m;
    if (i >= params.var_count * m) { return; }
    let v = params.var_start + i / m;
    let k = i % m;
    let mask = joint_cams[v];
    let j = v % params.joints;
    let frame_base = (pf_frames[v / params.joints] - params.chunk_first_frame) * params.frame_stride;
    let p = positions[v * m + k];
    var sum = 0.0;
    for (var c = 0u; c < params.cameras; c++) {
        if ((mask & (1u << c)) == 0u) { continue; }
        let cam = cameras[c];
        let x = cam.rt0.x * p.x + cam.rt0.y * p.y + cam.rt0.z * p.z + cam.rt0.w;
        let y = cam.rt1.x * p.x + cam.rt1.y * p.y + cam.rt1.z * p.z + cam.rt1.w;
        let z = cam.rt2.x * p.x + cam.rt2.y * p.y + cam.rt2.z * p.z + cam.rt2.w;
        if (z < MIN_DEPTH) { continue; }
        let inv_z = 1.0 / z;
        let nx = x * inv_z;
        let ny = y * inv_z;
        let r2 = nx * nx + ny * ny;
        if (r2 > cam.dist_k3_r2max.y) { continue; }
        let k1 = cam.dist.x;
        let k2 = cam.dist.y;
        let p1 = cam.dist.z;
        let p2 = cam.dist.w;
        let k3 = cam.dist_k3_r2max.x;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = nx * radial + 2.0 * p1 * nx * ny + p2 * (r2 + 2.0 * nx * nx);
        let dy = ny * radial + p1 * (r2 + 2.0 * ny * ny) + 2.0 * p2 * nx * ny;
        let u = cam.intrinsics.x * dx + cam.intrinsics.z;
        let w = cam.intrinsics.y * dy + cam.intrinsics.w;
        let mi = maps[c];
        sum += sample_map(frame_base + mi.offset + j * mi.cells, mi, u, w);
    }
    let n = countOneBits(mask);
    var mean = 0.0;
    if (n > 0u) { mean = sum / f32(n); }
    unary[v * m + k] = fast_ln(max(mean, params.floor));
}
