//! What an engine does; the schedule (`schedule.rs`) decides when. Each method is one stage,
//! one WGSL kernel on the GPU and its twin in `cpu/` on the CPU.

use super::types::{LimbBone, MapInfo};
use crate::model::camera::GpuCamera;
use crate::crf::{CrfParams, Graph, Side};
use crate::error::Result;
use std::ops::Range;

/// Everything an engine needs that stays fixed through a run.
pub struct Problem<'a> {
    pub graph: &'a Graph,
    pub positions: &'a [[f32; 4]],
    pub cameras: &'a [GpuCamera],
    pub maps: &'a [MapInfo],
    /// The frame of each person-frame, relative to the scene's first.
    pub pf_frames: &'a [u32],
    /// Per variable, the cameras whose data term counts (bit c for camera c): those whose
    /// detection of the person holds the joint. A variable no camera saw (0) has a flat data
    /// term (every hypothesis at the floor).
    pub joint_cams: &'a [u32],
    pub params: &'a CrfParams,
}

pub trait Engine {
    /// Names the engine and its device, for reports.
    fn backend(&self) -> String;
    fn prepare(&mut self, problem: &Problem) -> Result<()>;
    /// Data term of the variables `vars`, all of whose frames lie in the heat-map chunk that
    /// starts at `chunk_first_frame` (`frame_stride` floats per frame).
    fn data_term(&mut self, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()>;
    /// Set the data term directly (log potentials, [V * M]), for BP on given potentials.
    fn set_unary(&mut self, unary: &[f32]) -> Result<()>;
    /// All messages to the uniform distribution.
    fn reset_messages(&mut self) -> Result<()>;
    /// beliefs = data term + incoming messages, normalised.
    fn beliefs(&mut self, vars: Range<usize>) -> Result<()>;
    /// New messages of temporal factors `factors`, from the current beliefs.
    fn temporal(&mut self, factors: Range<usize>) -> Result<()>;
    fn collision(&mut self, factors: Range<usize>) -> Result<()>;
    /// New messages of limb factors `factors`, from the current beliefs.
    fn limb(&mut self, factors: Range<usize>) -> Result<()>;
    /// Each limb factor's shape (`LimbBone`): the person's length of the bone, metres, the
    /// factor's 1 / (2 sigma^2) (`CrfParams::limb_coef`) and its rise term. All 0 until set.
    fn set_limb_bones(&mut self, bones: &[LimbBone]) -> Result<()>;
    /// New messages of the temporal blocks of `side` (`crf::Blocks`, made in `prepare`), from
    /// the current evidence, reading separator messages from half `parity` of their buffer and
    /// writing the other.
    fn chain(&mut self, side: Side, parity: u32) -> Result<()>;
    /// The chosen hypothesis of every variable, and its estimate: (x, y, z, confidence), the
    /// belief-weighted mean of the hypotheses near the chosen one and their belief mass.
    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)>;
    fn read_beliefs(&mut self) -> Result<Vec<f32>>;
    fn read_unary(&mut self) -> Result<Vec<f32>>;
    fn read_messages(&mut self) -> Result<Vec<f32>>;
    /// Wait until queued work is done (for stage timings).
    fn finish(&mut self) -> Result<()>;
}
