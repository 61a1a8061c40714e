//! Structs shared with the WGSL kernels: `#[repr(C)]`, no vec3, sizes checked against naga's
//! layout of the WGSL declarations in `tests/shader_layout.rs`.

use bytemuck::{Pod, Zeroable};

/// Per person-frame, for the data term (`struct PersonFrame` in data_term.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PfInfo {
    /// Frame relative to the scene's first frame.
    pub frame: u32,
    /// Bit c set when camera c sees the person at this frame.
    pub cam_mask: u32,
    pub n_cams: u32,
    pub _pad: u32,
}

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
    /// Temporal: -coef * r^power is the log factor. Collision: log f = -softplus(coef * (centre - d)).
    pub power: u32,
    pub coef: f32,
    pub centre: f32,
    /// First message slot of this factor type.
    pub slot_base: u32,
    /// Argmax: squared radius (m^2) of the confidence mass around the chosen point (5 cm, the
    /// design card's).
    pub radius2: f32,
    /// Messages: new = normalise((1 - damping) * computed + damping * old), in the log domain.
    pub damping: f32,
    /// Argmax: squared radius (m^2) of the belief-weighted mean around the chosen point.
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
