//! An engine that times each stage of the engine it wraps: every call is followed by
//! `finish()`, so a GPU's figures are each kernel's own (no overlap between dispatches, one
//! submission per call: a little slower overall than an untimed run). For `posefuse bench`.

use super::engine::{Engine, Problem};
use crate::crf::Side;
use crate::error::Result;
use std::ops::Range;
use std::time::Instant;

pub struct StageTimer<'a> {
    inner: &'a mut dyn Engine,
    /// (stage, seconds, calls), in the order the stages were first called.
    pub stages: Vec<(&'static str, f64, usize)>,
}

impl<'a> StageTimer<'a> {
    pub fn new(inner: &'a mut dyn Engine) -> StageTimer<'a> {
        StageTimer { inner, stages: Vec::new() }
    }

    fn timed<T>(&mut self, stage: &'static str, f: impl FnOnce(&mut dyn Engine) -> Result<T>) -> Result<T> {
        self.inner.finish()?;
        let t = Instant::now();
        let out = f(self.inner)?;
        self.inner.finish()?;
        let s = t.elapsed().as_secs_f64();
        match self.stages.iter_mut().find(|e| e.0 == stage) {
            Some(e) => {
                e.1 += s;
                e.2 += 1;
            }
            None => self.stages.push((stage, s, 1)),
        }
        Ok(out)
    }
}

impl Engine for StageTimer<'_> {
    fn backend(&self) -> String {
        self.inner.backend()
    }
    fn prepare(&mut self, problem: &Problem) -> Result<()> {
        self.timed("prepare", |e| e.prepare(problem))
    }
    fn data_term(&mut self, vars: Range<usize>, chunk_first_frame: usize, heat: &[f32], frame_stride: usize) -> Result<()> {
        self.timed("data_term", |e| e.data_term(vars, chunk_first_frame, heat, frame_stride))
    }
    fn set_unary(&mut self, unary: &[f32]) -> Result<()> {
        self.inner.set_unary(unary)
    }
    fn reset_messages(&mut self) -> Result<()> {
        self.timed("reset", |e| e.reset_messages())
    }
    fn beliefs(&mut self, vars: Range<usize>) -> Result<()> {
        self.timed("beliefs", |e| e.beliefs(vars))
    }
    fn temporal(&mut self, factors: Range<usize>) -> Result<()> {
        self.timed("temporal", |e| e.temporal(factors))
    }
    fn collision(&mut self, factors: Range<usize>) -> Result<()> {
        self.timed("collision", |e| e.collision(factors))
    }
    fn limb(&mut self, factors: Range<usize>) -> Result<()> {
        self.timed("limb", |e| e.limb(factors))
    }
    fn set_limb_bones(&mut self, bones: &[crate::bp::types::LimbBone]) -> Result<()> {
        self.timed("lengths", |e| e.set_limb_bones(bones))
    }
    fn chain(&mut self, side: Side, parity: u32) -> Result<()> {
        self.timed("chain", |e| e.chain(side, parity))
    }
    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
        self.timed("argmax", |e| e.argmax())
    }
    fn read_beliefs(&mut self) -> Result<Vec<f32>> {
        self.inner.read_beliefs()
    }
    fn read_unary(&mut self) -> Result<Vec<f32>> {
        self.inner.read_unary()
    }
    fn read_messages(&mut self) -> Result<Vec<f32>> {
        self.inner.read_messages()
    }
    fn finish(&mut self) -> Result<()> {
        self.inner.finish()
    }
}
