//! The one host schedule, the same for both engines: stream the heat maps through the data
//! term in chunks of frames, then run BP iterations in the order the schedule names.

use super::engine::Engine;
use crate::crf::{CrfParams, Graph, Schedule, Side};
use crate::error::Result;
use crate::model::heatmap::HeatMaps;

/// The chunks [f0, f1) of `frames` frames, `chunk_frames` at a time.
pub fn chunks(frames: usize, chunk_frames: usize) -> Vec<(usize, usize)> {
    let c = chunk_frames.max(1);
    (0..frames).step_by(c).map(|f0| (f0, (f0 + c).min(frames))).collect()
}

/// Data term of every variable, one chunk of frames at a time; `heat(f0, n)` gives the heat
/// maps of frames [f0, f0 + n) (relative), so that only one chunk is held at once.
pub fn data_term(engine: &mut dyn Engine, graph: &Graph, chunks: &[(usize, usize)], mut heat: impl FnMut(usize, usize) -> Result<HeatMaps>) -> Result<()> {
    for &(f0, f1) in chunks {
        let vars = graph.frame_vars[f0]..graph.frame_vars[f1];
        if vars.is_empty() {
            continue;
        }
        let h = heat(f0, f1 - f0)?;
        engine.data_term(vars, f0, &h.data, h.frame_stride())?;
    }
    Ok(())
}

/// BP from the data term: messages reset, then `params.iterations` iterations.
pub fn belief_propagation(engine: &mut dyn Engine, graph: &Graph, params: &CrfParams) -> Result<()> {
    belief_propagation_with(engine, graph, params, &mut |_, _| Ok(()))
}

/// `belief_propagation`, calling `iteration_done(i, engine)` after iteration i (1-based) is
/// recorded (a reader of the engine's state waits for it).
pub fn belief_propagation_with(engine: &mut dyn Engine, graph: &Graph, params: &CrfParams, iteration_done: &mut dyn FnMut(usize, &mut dyn Engine) -> Result<()>) -> Result<()> {
    let all_vars = 0..graph.num_vars;
    engine.reset_messages()?;
    engine.beliefs(all_vars.clone())?;
    let (temporal, collision, limb) = (!graph.temporal.is_empty(), !graph.collision.is_empty(), !graph.limb.is_empty());
    for it in 1..=params.iterations {
        if params.schedule == Schedule::Flooding {
            // Every group from the same beliefs: each factor reads only its own old messages.
            if temporal {
                engine.temporal(0..graph.temporal.len())?;
            }
            if collision {
                engine.collision(0..graph.collision.len())?;
            }
            if limb {
                engine.limb(0..graph.limb.len())?;
            }
            engine.beliefs(all_vars.clone())?;
            iteration_done(it, engine)?;
            continue;
        }
        // Right (and unpaired) joints' chains, then the collision and limb factors, then the
        // left joints' chains, then collision and limbs again: each side's chains see the other
        // side's latest messages. Measured: with both sides updated together the beliefs still
        // move by 1.4e-4 between iterations 4 and 5, this way by 6e-7 (docs/DESIGN.md). Each
        // round of limb messages carries evidence one bone along the skeleton.
        let parity = ((it - 1) % 2) as u32;
        let sides: &[Side] = if temporal { &[Side::Right, Side::Left] } else { &[Side::Right] };
        for &side in sides {
            if temporal {
                engine.chain(side, parity)?;
                engine.beliefs(all_vars.clone())?;
            }
            if collision {
                engine.collision(0..graph.collision.len())?;
                engine.beliefs(all_vars.clone())?;
            }
            for _ in 0..if limb { params.limb_rounds } else { 0 } {
                engine.limb(0..graph.limb.len())?;
                engine.beliefs(all_vars.clone())?;
            }
        }
        iteration_done(it, engine)?;
    }
    Ok(())
}
