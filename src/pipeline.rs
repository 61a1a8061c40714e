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

    let positions = hypotheses::generate(scene, &pfs, &cfg.hypotheses);
    let graph = Graph::build(&pfs, scene.frames(), cfg.hypotheses.m, cfg.crf.factors);
    lap("hypotheses", &mut timings);

    let cameras: Vec<_> = scene.cameras.iter().map(|c| c.gpu()).collect();
    let (maps, infos) = engine_inputs(scene, &pfs)?;
    engine.prepare(&Problem { graph: &graph, positions: &positions, cameras: &cameras, maps: &maps, pfs: &infos, params: &cfg.crf })?;
    let chunk = if cfg.chunk_frames == 0 { scene.frames() } else { cfg.chunk_frames };
    schedule::data_term(engine, &graph, &scene.heatmaps, chunk)?;
    engine.finish()?;
    lap("data_term", &mut timings);

    schedule::belief_propagation(engine, &graph, &cfg.crf)?;
    engine.finish()?;
    lap("bp", &mut timings);

    let (chosen, confidence) = engine.argmax()?;
    lap("argmax", &mut timings);

    let m = cfg.hypotheses.m;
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
