//! The CPU/GPU contract, checked on a user's own input (`posefuse verify`): both engines run
//! the same windows (same association, hypotheses and factor graph) and are compared stage by
//! stage. What must hold on any adapter:
//!
//! - the data term within `data_term` (log domain) of the CPU's;
//! - every belief within `belief` of the CPU's, as a probability;
//! - the same chosen hypothesis for every variable whose two most likely states (on the CPU)
//!   are more than twice `belief` apart, as probabilities (closer than that, engines whose
//!   beliefs differ by up to `belief` may rank them either way);
//! - where the chosen hypotheses agree, estimates within `position_m` (each coordinate) and
//!   confidences within `confidence`.
//!
//! The engines are compared on the same problem: the host's own choices between BP
//! iterations, the limb factors' bone lengths re-estimated from the beliefs
//! (`Window::solve`), are the CPU run's for both (`SameBones`). Those choices take each
//! variable's most likely hypothesis: where an intermediate iteration's beliefs tie, the
//! engines' 1e-6 differences pick different hypotheses, a bone's median moves, and the run
//! on its own bones differs by far more than the engines do (measured: the built-in scene
//! under `--schedule sweep`, beliefs 1.04e-2 apart on its own bones against 1.2e-6 on the
//! CPU's). A GPU reconstruction can therefore differ past these bounds where that happens.
//!
//! Bit-for-bit equality is not part of it: GPU compilers may fuse a multiply and an add where
//! the CPU rounds twice, and other drivers order what the WGSL leaves open differently.

use crate::bp::engine::Engine;
use crate::config::Config;
use crate::error::Result;
use crate::fastmath::exp;
use crate::pipeline::{Checkpoint, Solved, Window, windows};
use crate::input::scene::Scene;
use serde::Serialize;

/// The bounds of the contract (module doc).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Tolerances {
    pub data_term: f32,
    pub belief: f32,
    pub position_m: f32,
    pub confidence: f32,
}

impl Default for Tolerances {
    /// At least a hundred times the largest differences measured on lavapipe (docs/DESIGN.md),
    /// leaving room for compilers that fuse multiply-adds differently.
    fn default() -> Self {
        Tolerances { data_term: 1e-4, belief: 1e-4, position_m: 1e-3, confidence: 1e-3 }
    }
}

/// How far the GPU engine is from the CPU engine on one input.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Agreement {
    pub windows: usize,
    pub variables: usize,
    /// Variables with the same chosen hypothesis on both engines.
    pub identical: usize,
    /// Variables whose two most likely states are within twice the belief bound (on the CPU),
    /// and how many of them the engines chose differently (allowed).
    pub near_ties: usize,
    pub near_ties_differing: usize,
    /// Variables chosen differently that are not near ties: the contract broken.
    pub differing: usize,
    /// Largest differences: data term (log), belief (probability), estimate (metres, where the
    /// choices agree), confidence.
    pub data_term: f32,
    pub belief: f32,
    pub position_m: f32,
    pub confidence: f32,
}

impl Agreement {
    /// What breaks the contract, one line per stage (empty when it holds).
    pub fn failures(&self, tol: &Tolerances) -> Vec<String> {
        let mut out = Vec::new();
        if self.data_term > tol.data_term {
            out.push(format!("data term: differs by {:.2e} (log), bound {:.0e}", self.data_term, tol.data_term));
        }
        if self.belief > tol.belief {
            out.push(format!("beliefs: differ by {:.2e}, bound {:.0e}", self.belief, tol.belief));
        }
        if self.differing > 0 {
            out.push(format!("argmax: {} of {} variables chosen differently where no near tie allows it", self.differing, self.variables));
        }
        if self.position_m > tol.position_m {
            out.push(format!("estimate: positions differ by {:.2e} m, bound {:.0e}", self.position_m, tol.position_m));
        }
        if self.confidence > tol.confidence {
            out.push(format!("estimate: confidences differ by {:.2e}, bound {:.0e}", self.confidence, tol.confidence));
        }
        out
    }

    fn add(&mut self, o: Agreement) {
        self.windows += o.windows;
        self.variables += o.variables;
        self.identical += o.identical;
        self.near_ties += o.near_ties;
        self.near_ties_differing += o.near_ties_differing;
        self.differing += o.differing;
        self.data_term = self.data_term.max(o.data_term);
        self.belief = self.belief.max(o.belief);
        self.position_m = self.position_m.max(o.position_m);
        self.confidence = self.confidence.max(o.confidence);
    }
}

/// Largest |a - b| (NaN counts as infinitely far).
fn max_abs(a: &[f32], b: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    a.iter().zip(b).map(|(x, y)| if x.is_nan() || y.is_nan() { f32::INFINITY } else { (f(*x) - f(*y)).abs() }).fold(0.0, f32::max)
}

/// The two largest probabilities of a log belief.
fn best_two(b: &[f32]) -> (f32, f32) {
    b.iter().fold((0.0f32, 0.0f32), |(p1, p2), &x| {
        let p = exp(x);
        if p > p1 { (p, p1) } else { (p1, p2.max(p)) }
    })
}

/// What one engine gave for one window: its data term, beliefs and choices.
struct Observed {
    unary: Vec<f32>,
    beliefs: Vec<f32>,
    solved: Solved,
}

/// An engine whose limb bones are the ones the host gave the CPU run, call by call: recorded
/// on the CPU run (`replay` None), replayed on the other.
struct SameBones<'a> {
    inner: &'a mut dyn Engine,
    bones: &'a mut Vec<Vec<crate::bp::types::LimbBone>>,
    replay: Option<usize>,
}

impl Engine for SameBones<'_> {
    fn backend(&self) -> String {
        self.inner.backend()
    }
    fn prepare(&mut self, problem: &crate::bp::engine::Problem) -> Result<()> {
        self.inner.prepare(problem)
    }
    fn data_term(&mut self, vars: std::ops::Range<usize>, first: usize, heat: &[f32], stride: usize) -> Result<()> {
        self.inner.data_term(vars, first, heat, stride)
    }
    fn set_unary(&mut self, unary: &[f32]) -> Result<()> {
        self.inner.set_unary(unary)
    }
    fn reset_messages(&mut self) -> Result<()> {
        self.inner.reset_messages()
    }
    fn beliefs(&mut self, vars: std::ops::Range<usize>) -> Result<()> {
        self.inner.beliefs(vars)
    }
    fn temporal(&mut self, factors: std::ops::Range<usize>) -> Result<()> {
        self.inner.temporal(factors)
    }
    fn collision(&mut self, factors: std::ops::Range<usize>) -> Result<()> {
        self.inner.collision(factors)
    }
    fn limb(&mut self, factors: std::ops::Range<usize>) -> Result<()> {
        self.inner.limb(factors)
    }
    fn set_limb_bones(&mut self, bones: &[crate::bp::types::LimbBone]) -> Result<()> {
        match &mut self.replay {
            None => {
                self.bones.push(bones.to_vec());
                self.inner.set_limb_bones(bones)
            }
            Some(k) => {
                let same = self.bones.get(*k).map_or(bones, Vec::as_slice);
                *k += 1;
                self.inner.set_limb_bones(same)
            }
        }
    }
    fn chain(&mut self, side: crate::crf::Side, parity: u32) -> Result<()> {
        self.inner.chain(side, parity)
    }
    fn argmax(&mut self) -> Result<(Vec<u32>, Vec<[f32; 4]>)> {
        self.inner.argmax()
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

fn observe(window: &mut Window, scene: &Scene, cfg: &Config, engine: &mut dyn Engine) -> Result<Observed> {
    let (mut unary, mut beliefs) = (Vec::new(), Vec::new());
    let solved = window.solve(scene, cfg, engine, &mut |_| {}, &mut |at, e| {
        match at {
            Checkpoint::DataTerm => unary = e.read_unary()?,
            Checkpoint::Bp => beliefs = e.read_beliefs()?,
        }
        Ok(())
    })?;
    Ok(Observed { unary, beliefs, solved })
}

fn compare(c: &Observed, g: &Observed, tol: &Tolerances) -> Agreement {
    let n = c.solved.chosen.len();
    let m = c.beliefs.len() / n.max(1);
    let mut a = Agreement { windows: 1, variables: n, ..Default::default() };
    a.data_term = max_abs(&c.unary, &g.unary, |x| x);
    a.belief = max_abs(&c.beliefs, &g.beliefs, exp);
    for v in 0..n {
        let (p1, p2) = best_two(&c.beliefs[v * m..(v + 1) * m]);
        let tie = p1 - p2 <= 2.0 * tol.belief;
        a.near_ties += usize::from(tie);
        if c.solved.chosen[v] == g.solved.chosen[v] {
            a.identical += 1;
            let (ce, ge) = (c.solved.estimate[v], g.solved.estimate[v]);
            a.position_m = a.position_m.max(max_abs(&ce[..3], &ge[..3], |x| x));
            a.confidence = a.confidence.max((ce[3] - ge[3]).abs());
        } else if tie {
            a.near_ties_differing += 1;
        } else {
            a.differing += 1;
        }
    }
    a
}

/// Both engines on every window of `scene` (as `reconstruct` cuts it), compared stage by stage.
pub fn verify(scene: &Scene, cfg: &Config, cpu: &mut dyn Engine, gpu: &mut dyn Engine, tol: &Tolerances) -> Result<Agreement> {
    cfg.check()?;
    scene.validate(&scene.name)?;
    let mut total = Agreement::default();
    for (s0, s1) in windows(cfg, scene.frames) {
        let sub = scene.select_frames(scene.first_frame + s0, scene.first_frame + s1 - 1)?;
        // Each engine solves its own copy of the window: the same association, hypotheses and
        // graph (they are deterministic), its own heat-map chunks.
        let (Some(mut wc), Some(mut wg)) = (Window::prepare(&sub, cfg)?, Window::prepare(&sub, cfg)?) else { continue };
        let mut bones = Vec::new();
        let c = observe(&mut wc, &sub, cfg, &mut SameBones { inner: cpu, bones: &mut bones, replay: None })?;
        let g = observe(&mut wg, &sub, cfg, &mut SameBones { inner: gpu, bones: &mut bones, replay: Some(0) })?;
        total.add(compare(&c, &g, tol));
    }
    if total.windows == 0 {
        return Err(crate::pipeline::no_person(scene));
    }
    Ok(total)
}
