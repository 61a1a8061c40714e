//! What the engines share with the WGSL kernels: the uniform and input structs (`#[repr(C)]`,
//! no vec3; sizes and offsets checked against naga's layout of the WGSL declarations in
//! `tests/shaders.rs`), the constants (emitted into every shader by `wgsl_constants`), and the
//! uniforms of each dispatch, built the same way for both engines.

use crate::crf::{Blocks, CrfParams, Graph};
use bytemuck::{Pod, Zeroable};
use std::ops::Range;

/// One camera's heat-map geometry (`struct MapInfo` in data_term.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MapInfo {
    pub width: u32,
    pub height: u32,
    pub inv_scale: f32,
    /// Offset of joint 0's map within one frame's block of maps.
    pub offset: u32,
    /// Cells per map (width * height).
    pub cells: u32,
    pub _pad: [u32; 3],
}

/// One limb factor's shape (`struct LimbBone` in limb.wgsl): log f = -min(coef (d - length)^2 +
/// max(0, rise_margin - (x_first - x_second) . rise.xyz)^2, cap), d the distance between the
/// bone's joints, cap the most the factor takes off (`CrfParams::limb_cap_nats`, or
/// `UNSEEN_LIMB_CAP_NATS`). The second term keeps an ankle below its knee along the world's up:
/// rise = sqrt(k) up and rise_margin = sqrt(k) h, so that it is k (h - height of the knee
/// above the ankle)^2 where the knee stands less than h above the ankle; 0 for other bones.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct LimbBone {
    pub length: f32,
    pub coef: f32,
    pub rise_margin: f32,
    pub cap: f32,
    /// x, y, z; w unused.
    pub rise: [f32; 4],
}

/// Uniform of the data-term dispatch (`struct DataParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DataParams {
    /// First variable of this dispatch and how many.
    pub var_start: u32,
    pub var_count: u32,
    pub m: u32,
    pub joints: u32,
    /// First frame held by the heat-map buffer, and floats per frame in it.
    pub chunk_first_frame: u32,
    pub frame_stride: u32,
    pub floor: f32,
    pub cameras: u32,
}

/// Uniform of the message, belief and argmax dispatches (`struct BpParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BpParams {
    /// First item (factor or variable) of this dispatch, and how many.
    pub start: u32,
    pub count: u32,
    pub m: u32,
    /// Temporal: -coef * r^power is the log factor. Collision: log f = -softplus(coef * (centre
    /// - d)). Limb: the largest penalty of a factor, nats.
    pub power: u32,
    pub coef: f32,
    pub centre: f32,
    /// First message slot of this factor type.
    pub slot_base: u32,
    /// Argmax: squared radius (m^2) of the confidence mass around the chosen point
    /// (`CONFIDENCE_RADIUS_M`).
    pub radius2: f32,
    /// Messages: new = normalise((1 - damping) * computed + damping * old), in the log domain.
    pub damping: f32,
    /// Argmax: squared radius (m^2) of the belief-weighted mean around the chosen point
    /// (`MEAN_RADIUS_M`).
    pub mean_radius2: f32,
    /// Chain: which half of the separator buffer is read (the other is written).
    pub parity: u32,
    /// Chain: blocks in the graph (the separator buffer's stride between its halves).
    pub total: u32,
    /// Chain: floats of scratch per workgroup.
    pub scratch_stride: u32,
    /// Chain: the steps of each block's forward-backward this dispatch runs, first and end
    /// (`gpu::chain_steps_per_dispatch`).
    pub step_begin: u32,
    pub step_end: u32,
    pub _pad: u32,
}

/// Largest M the kernels accept (workgroup memory on the GPU, stack arrays on the CPU).
pub const MAX_M: usize = 128;
/// Invocations per workgroup of every kernel.
pub const WG: u32 = 64;
/// Variables of one factor kernel's workgroup arrays: the three of a temporal factor.
const FACTOR_ROLES: usize = 3;

/// Radius of the confidence mass around the chosen hypothesis, metres.
pub const CONFIDENCE_RADIUS_M: f32 = 0.05;
/// Radius of the belief-weighted mean around the chosen hypothesis, metres. 10 cm by
/// measurement (docs/DESIGN.md): on the Pose2Sim demo 5 cm leaves a longer worst bone (1.27x
/// vs 1.17x its median); half a forearm keeps a left/right ghost out.
const MEAN_RADIUS_M: f32 = 0.10;

/// The flooding kernel's trust bounds (`bp/cpu/temporal.rs` says why each holds).
/// e^-64: a scaled sum at least this large of its scale is exact to f32's rounding.
pub const TRUSTED_SUM: f32 = f32::from_bits(0x114b_4ea4);
/// An untrusted sum is below its scale + ln(e^-64 + 128 e^-86.6 + 8 * 2^-126) < scale - 63.
pub const UNTRUSTED_BOUND: f32 = -63.0;
/// A term at least this far below the largest term of a log-sum-exp over M <= 128 terms changes
/// it by less than e^-29 relative: nothing in f32.
pub const NEGLIGIBLE_NATS: f32 = 34.0;
/// The bound of a trusted sum: below any real one, finite (WGSL has no infinities).
pub const TRUSTED: f32 = -3.0e38;

/// An f32 as an exact WGSL literal (hexadecimal, so that no value is rounded twice).
fn wgsl_f32(x: f32) -> String {
    assert!(x.is_finite(), "{x} has no WGSL literal");
    let bits = x.to_bits();
    let sign = if bits >> 31 == 1 { "-" } else { "" };
    let (exp, man) = ((bits >> 23) & 0xff, bits & 0x7f_ffff);
    match exp {
        0 if man == 0 => format!("{sign}0.0f"),
        0 => format!("{sign}0x0.{:06x}p-126f", man << 1),
        _ => format!("{sign}0x1.{:06x}p{:+}f", man << 1, exp as i32 - 127),
    }
}

/// The constants every kernel shares with the CPU code, as WGSL declarations: prepended to each
/// shader's source (`bp::gpu::shader_source`), so that each value is written once, in Rust.
pub fn wgsl_constants() -> String {
    use crate::fastmath as fm;
    let u32s: [(&str, u32); 7] = [
        ("MAX_M", MAX_M as u32),
        ("MAX_FACTORS_PER_VAR", crate::crf::MAX_FACTORS_PER_VAR as u32),
        ("WG", WG),
        ("FACTOR_STATES", (FACTOR_ROLES * MAX_M) as u32),
        ("NO_SLOT", crate::crf::NO_SLOT),
        ("NO_BLOCK", crate::crf::NO_BLOCK),
        ("RECIP_MAGIC", fm::RECIP_MAGIC),
    ];
    let f32s: [(&str, f32); 30] = [
        ("EXP_MIN_ARG", fm::EXP_MIN_ARG),
        ("EXP_MAX_ARG", fm::EXP_MAX_ARG),
        ("EXP2_MIN_ARG", fm::EXP2_MIN_ARG),
        ("SMALLEST_NORMAL", f32::MIN_POSITIVE),
        ("LOG2E", fm::LOG2E),
        ("LN2_HI", fm::LN2_HI),
        ("LN2_LO", fm::LN2_LO),
        ("LN2", fm::LN2),
        ("SQRT2", fm::SQRT2),
        ("E0", fm::E0),
        ("E1", fm::E1),
        ("E2", fm::E2),
        ("E3", fm::E3),
        ("E4", fm::E4),
        ("E5", fm::E5),
        ("T3", fm::T3),
        ("T5", fm::T5),
        ("T7", fm::T7),
        ("T9", fm::T9),
        ("X0", fm::X0),
        ("X1", fm::X1),
        ("X2", fm::X2),
        ("X3", fm::X3),
        ("X4", fm::X4),
        ("X5", fm::X5),
        ("TRUSTED_SUM", TRUSTED_SUM),
        ("UNTRUSTED_BOUND", UNTRUSTED_BOUND),
        ("NEGLIGIBLE_NATS", NEGLIGIBLE_NATS),
        ("TRUSTED", TRUSTED),
        ("MIN_DEPTH", crate::model::camera::MIN_DEPTH as f32),
    ];
    let mut s = String::from("// Generated from the Rust constants (src/bp/types.rs: wgsl_constants).\n");
    for (name, v) in u32s {
        s.push_str(&format!("const {name}: u32 = {v:#x}u;\n"));
    }
    for (name, v) in f32s {
        s.push_str(&format!("const {name}: f32 = {};\n", wgsl_f32(v)));
    }
    s
}

/// Uniforms of each BP dispatch, shared by both engines (`start` and `count` as given).
pub fn temporal_params(graph: &Graph, params: &CrfParams, factors: Range<usize>) -> BpParams {
    BpParams {
        start: factors.start as u32,
        count: factors.len() as u32,
        m: graph.m as u32,
        power: params.temporal_power,
        coef: params.temporal_coef(),
        centre: 0.0,
        slot_base: 0,
        damping: params.effective_damping(),
        ..Default::default()
    }
}

pub fn chain_params(graph: &Graph, params: &CrfParams, all: &Blocks, blocks: Range<usize>, parity: u32) -> BpParams {
    // slot_base: the first collision slot, where a block's evidence starts.
    BpParams { parity, total: all.blocks.len() as u32, slot_base: graph.slots().collision_base() as u32, ..temporal_params(graph, params, blocks) }
}

pub fn collision_params(graph: &Graph, params: &CrfParams, factors: Range<usize>) -> BpParams {
    BpParams {
        start: factors.start as u32,
        count: factors.len() as u32,
        m: graph.m as u32,
        power: 0,
        coef: params.collision_sharpness_per_m,
        centre: params.collision_centre_m,
        slot_base: graph.slots().collision_base() as u32,
        damping: params.effective_damping(),
        ..Default::default()
    }
}

pub fn limb_params(graph: &Graph, params: &CrfParams, factors: Range<usize>) -> BpParams {
    BpParams {
        start: factors.start as u32,
        count: factors.len() as u32,
        m: graph.m as u32,
        slot_base: graph.slots().limb_base() as u32,
        damping: params.effective_damping(),
        ..Default::default()
    }
}

pub fn var_params(graph: &Graph, vars: Range<usize>) -> BpParams {
    BpParams {
        start: vars.start as u32,
        count: vars.len() as u32,
        m: graph.m as u32,
        radius2: CONFIDENCE_RADIUS_M * CONFIDENCE_RADIUS_M,
        mean_radius2: MEAN_RADIUS_M * MEAN_RADIUS_M,
        ..Default::default()
    }
}
