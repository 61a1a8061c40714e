//! What an engine does; the schedule (`schedule.rs`) decides when. Each method is one stage,
//! one WGSL kernel on the GPU and its twin in `cpu/` on the CPU.

use super::types::{MapInfo, PfInfo};
use crate::camera::GpuCamera;
use crate::crf::{CrfParams, Graph, Side};
use crate::error::Result;
use std::ops::Range;

/// Everything an engine needs that stays fixed through a run.
pub struct Problem<'a> {
    pub graph: &'a Graph,
    pub positions: &'a [[f32; 4]],
    pub cameras: &'a [GpuCamera],
    pub maps: &'a [MapInfo],
    pub pfs: &'a [PfInfo],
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
