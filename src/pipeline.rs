//! The whole method: association -> hypotheses -> data term -> BP -> argmax -> 3D poses.

use crate::associate::{AssocConfig, PersonFrame, associate};
use crate::body::NUM_JOINTS;
use crate::bp::engine::{Engine, Problem};
use crate::bp::schedule;
use crate::bp::types::{MapInfo, PfInfo};
use crate::crf::{CrfParams, Graph};
use crate::error::{Error, Result};
use crate::hypotheses::{self, HypConfig};
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Frames of heat maps per chunk unless `Config::chunk_frames` says otherwise.
pub const DEFAULT_CHUNK_FRAMES: usize = 64;

/// Every option that shapes a reconstruction. Plain fields with defaults.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Config {
    pub association: AssocConfig,
    pub hypotheses: HypConfig,
    pub crf: CrfParams,
    /// Frames of heat maps per data-term upload (0: all at once).
    #[serde(skip)]
    pub chunk_frames: usize,
}

impl Config {
    pub fn check(&self) -> Result<()> {
        self.crf.check()?;
        let m = self.hypotheses.m;
        if m == 0 || m % 8 != 0 || m > crate::bp::cpu::MAX_M {
            return Err(Error::Config(format!("--hypotheses must be a multiple of 8 between 8 and {}, got {m}", crate::bp::cpu::MAX_M)));
        }
        if !(self.association.iou_min >= 0.0 && self.association.iou_min <= 1.0) {
            return Err(Error::Config(format!("--iou must be in [0, 1], got {}", self.association.iou_min)));
        }
        if !(self.association.ray_distance_m > 0.0) {
            return Err(Error::Config("--ray-distance must be positive (metres)".into()));
        }
        Ok(())
    }
}

/// One person at one frame: joints (x, y, z metres, confidence).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseFrame {
    pub person: usize,
    /// Absolute frame number.
    pub frame: usize,
    pub joints: [[f32; 4]; NUM_JOINTS],
}

#[derive(Clone, Debug)]
pub struct Reconstruction {
    pub poses: Vec<PoseFrame>,
    pub people: usize,
    /// The chosen hypothesis of every variable (for engine comparisons).
    pub chosen: Vec<u32>,
    /// Seconds per stage, in pipeline order.
    pub timings: Vec<(&'static str, f64)>,
    pub backend: String,
}

/// The per-stage inputs of the engines, derived from the scene and the association.
pub fn engine_inputs(scene: &Scene, pfs: &[PersonFrame]) -> Result<(Vec<MapInfo>, Vec<PfInfo>)> {
    if scene.cameras.len() > 32 {
        return Err(Error::input(&scene.name, format!("{} cameras; at most 32 are supported", scene.cameras.len())));
    }
    let maps = scene
        .heatmaps
        .layouts
        .iter()
        .enumerate()
        .map(|(c, l)| MapInfo {
            width: l.width,
            height: l.height,
            inv_scale: 1.0 / l.scale,
            offset: scene.heatmaps.offset_in_frame(c, 0) as u32,
            cells: l.cells() as u32,
            _pad: [0; 3],
        })
        .collect();
    let infos = pfs
        .iter()
        .map(|pf| PfInfo {
            frame: pf.frame as u32,
            cam_mask: pf.views.iter().fold(0u32, |m, &(c, _)| m | (1 << c)),
            n_cams: pf.views.len() as u32,
            _pad: 0,
        })
        .collect();
    Ok((maps, infos))
}

/// Reconstruct every person in the scene with `engine`.
pub fn reconstruct(scene: &Scene, cfg: &Config, engine: &mut dyn Engine) -> Result<Reconstruction> {
    cfg.check()?;
    scene.validate(&scene.name)?;
    let mut timings = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |name: &'static str, timings: &mut Vec<(&'static str, f64)>| {
        timings.push((name, clock.elapsed().as_secs_f64()));
        clock = Instant::now();
    };

    let pfs = associate(scene, &cfg.association);
    lap("association", &mut timings);
    if pfs.is_empty() {
        return Err(Error::EmptyScene(format!(
            "{}: no person is seen by two or more cameras in any of its {} frames",
            scene.name,
            scene.frames()
        )));
    }
    let people = pfs.iter().map(|p| p.person).max().map_or(0, |p| p + 1);

    // Heat maps a chunk of frames at a time (rendered from keypoints, or sliced), once for
    // the hypotheses and once for the data term, so that memory follows the chunk.
    let chunk = if cfg.chunk_frames == 0 { DEFAULT_CHUNK_FRAMES } else { cfg.chunk_frames };
    let m = cfg.hypotheses.m;
    let graph = Graph::build(&pfs, scene.frames(), m, cfg.crf.factors);
    let chunks: Vec<(usize, usize)> = (0..scene.frames()).step_by(chunk).map(|f0| (f0, (f0 + chunk).min(scene.frames()))).collect();
    let pf_range = |f0: usize, f1: usize| graph.frame_vars[f0] / NUM_JOINTS..graph.frame_vars[f1] / NUM_JOINTS;
    let mut positions = vec![[0.0f32; 4]; pfs.len() * NUM_JOINTS * m];
    let mut kept = None;
    for &(f0, f1) in &chunks {
        let r = pf_range(f0, f1);
        if r.is_empty() {
            continue;
        }
        let heat = scene.heat_chunk(f0, f1 - f0);
        hypotheses::generate_into(scene, &heat, &pfs[r.clone()], &cfg.hypotheses, &mut positions[r.start * NUM_JOINTS * m..r.end * NUM_JOINTS * m]);
        if chunks.len() == 1 {
            kept = Some(heat);
        }
    }
    lap("hypotheses", &mut timings);

    let cameras: Vec<_> = scene.cameras.iter().map(|c| c.gpu()).collect();
    let (maps, infos) = engine_inputs(scene, &pfs)?;
    engine.prepare(&Problem { graph: &graph, positions: &positions, cameras: &cameras, maps: &maps, pfs: &infos, params: &cfg.crf })?;
    for &(f0, f1) in &chunks {
        let vars = graph.frame_vars[f0]..graph.frame_vars[f1];
        if vars.is_empty() {
            continue;
        }
        let heat = match kept.take() {
            Some(h) => h,
            None => scene.heat_chunk(f0, f1 - f0),
        };
        engine.data_term(vars, f0, &heat.data, heat.frame_stride())?;
    }
    engine.finish()?;
    lap("data_term", &mut timings);

    schedule::belief_propagation(engine, &graph, &cfg.crf)?;
    engine.finish()?;
    lap("bp", &mut timings);

    let (chosen, confidence) = engine.argmax()?;
    lap("argmax", &mut timings);

    let poses = pfs
        .iter()
        .enumerate()
        .map(|(i, pf)| PoseFrame {
            person: pf.person,
            frame: scene.first_frame() + pf.frame,
            joints: std::array::from_fn(|j| {
                let v = i * NUM_JOINTS + j;
                let p = positions[v * m + chosen[v] as usize];
                [p[0], p[1], p[2], confidence[v]]
            }),
        })
        .collect();
    Ok(Reconstruction { poses, people, chosen, timings, backend: engine.backend() })
}
