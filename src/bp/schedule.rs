//! The one host schedule, the same for both engines: stream the heat maps through the data
//! term in chunks of frames, then run BP iterations in the order the schedule names.

use super::engine::Engine;
use crate::crf::{CrfParams, Graph, Schedule};
use crate::error::Result;
use crate::heatmap::HeatMaps;

/// Data term of every variable, `chunk_frames` frames of heat maps at a time.
pub fn data_term(engine: &mut dyn Engine, graph: &Graph, heat: &HeatMaps, chunk_frames: usize) -> Result<()> {
    let frames = heat.frames;
    let chunk = chunk_frames.max(1);
    let stride = heat.frame_stride();
    let mut f0 = 0;
    while f0 < frames {
        let f1 = (f0 + chunk).min(frames);
        let vars = graph.frame_vars[f0]..graph.frame_vars[f1];
        if !vars.is_empty() {
            engine.data_term(vars, f0, &heat.data[f0 * stride..f1 * stride], stride)?;
        }
        f0 = f1;
    }
    Ok(())
}

/// BP from the data term: messages reset, then `params.iterations` iterations.
pub fn belief_propagation(engine: &mut dyn Engine, graph: &Graph, params: &CrfParams) -> Result<()> {
    let all_vars = 0..graph.num_vars;
    engine.reset_messages()?;
    engine.beliefs(all_vars.clone())?;
    let (temporal, collision) = (!graph.temporal.is_empty(), !graph.collision.is_empty());
    for _ in 0..params.iterations {
        if params.schedule == Schedule::Flooding {
            // Both groups from the same beliefs: each factor reads only its own old messages.
            if temporal {
                engine.temporal(0..graph.temporal.len())?;
            }
            if collision {
                engine.collision(0..graph.collision.len())?;
            }
            engine.beliefs(all_vars.clone())?;
            continue;
        }
        if temporal {
            match params.schedule {
                Schedule::Parallel => {
                    engine.temporal(0..graph.temporal.len())?;
                    engine.beliefs(all_vars.clone())?;
                }
                _ => {
                    for (factors, vars) in graph.temporal_groups.iter().chain(graph.temporal_groups.iter().rev()) {
                        engine.temporal(factors.clone())?;
                        engine.beliefs(vars.clone())?;
                    }
                }
            }
        }
        if collision {
            engine.collision(0..graph.collision.len())?;
            engine.beliefs(all_vars.clone())?;
        }
    }
    Ok(())
}
