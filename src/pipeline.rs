//! The whole method: association -> hypotheses -> data term -> BP -> argmax -> 3D poses.

use crate::associate::{PersonFrame, associate};
use crate::model::body::NUM_JOINTS;
use crate::bp::engine::{Engine, Problem};
use crate::bp::schedule;
use crate::bp::types::{LimbBone, MapInfo};
use crate::config::{Config, DEFAULT_CHUNK_FRAMES};
use crate::crf::Graph;
use crate::error::{Error, Result};
use crate::hypotheses;
use crate::poses::{PoseFrame, Reconstruction};
use crate::evidence::JointViews;
use crate::model::heatmap::HeatMaps;
use crate::input::scene::Scene;
use std::time::Instant;

/// The engines' inputs that come from the scene and the association: each camera's heat-map
/// geometry, each person-frame's frame, and each variable's cameras (those that saw the joint,
/// `evidence`).
pub struct EngineInputs {
    pub maps: Vec<MapInfo>,
    pub pf_frames: Vec<u32>,
    pub joint_cams: Vec<u32>,
}

pub fn engine_inputs(scene: &Scene, pfs: &[PersonFrame], views: &JointViews) -> Result<EngineInputs> {
    if scene.cameras.len() > 32 {
        return Err(Error::input(&scene.name, format!("{} cameras; at most 32 are supported", scene.cameras.len())));
    }
    let (offsets, _) = crate::model::heatmap::HeatMaps::frame_offsets(&scene.layouts, NUM_JOINTS);
    let maps = scene
        .layouts
        .iter()
        .zip(offsets)
        .map(|(l, offset)| MapInfo { width: l.width, height: l.height, inv_scale: 1.0 / l.scale, offset: offset as u32, cells: l.cells() as u32, _pad: [0; 3] })
        .collect();
    let pf_frames = pfs.iter().map(|pf| pf.frame as u32).collect();
    Ok(EngineInputs { maps, pf_frames, joint_cams: views.cameras.clone() })
}

/// Reconstruct every person in the scene with `engine`.
///
/// A clip longer than `cfg.window` frames is cut into windows overlapping by `cfg.overlap()`
/// frames (`windows`); each window runs the whole method on its own, and keeps the frames
/// nearer its centre than its neighbours' (the overlap gives the frames near a border temporal
/// context from both sides). Identities are carried across windows by matching poses on the
/// shared frames. A window covering the clip gives exactly the single-window result.
/// Then one identity per person, ghosts left out (`identities::track`).
pub fn reconstruct(scene: &Scene, cfg: &Config, engine: &mut dyn Engine) -> Result<Reconstruction> {
    reconstruct_with_progress(scene, cfg, engine, &mut |_| {})
}

/// Where a reconstruction is: `done` of `total` steps, one step per window for its
/// hypotheses and data term and one per BP iteration (on the GPU engine, when it is queued).
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub done: u64,
    pub total: u64,
    pub window: usize,
    pub windows: usize,
}

/// The temporal windows of a clip of `frames` frames, as [start, end) relative to its first
/// frame: one covering it when it is at most `cfg.window` long (or `cfg.window` is 0), else
/// windows of `cfg.window` frames, each starting `cfg.overlap()` before the previous ends.
pub fn windows(cfg: &Config, frames: usize) -> Vec<(usize, usize)> {
    if cfg.window == 0 || frames <= cfg.window {
        return vec![(0, frames)];
    }
    let (w, o) = (cfg.window, cfg.overlap());
    let mut starts = vec![0];
    while starts.last().unwrap() + w < frames {
        starts.push(starts.last().unwrap() + w - o);
    }
    starts.into_iter().map(|s| (s, (s + w).min(frames))).collect()
}

/// `reconstruct`, reporting progress to `progress` as it goes.
pub fn reconstruct_with_progress(scene: &Scene, cfg: &Config, engine: &mut dyn Engine, progress: &mut dyn FnMut(Progress)) -> Result<Reconstruction> {
    cfg.check()?;
    scene.validate(&scene.name)?;
    let per_window = cfg.steps_per_window();
    let spans = windows(cfg, scene.frames);
    let mut rec = if spans.len() == 1 {
        let mut report = |done: u64| progress(Progress { done, total: per_window, window: 0, windows: 1 });
        reconstruct_window(scene, cfg, engine, &mut report)?
    } else {
        reconstruct_windows(scene, cfg, &spans, engine, progress)?
    };
    let clock = Instant::now();
    let (poses, tracked) = crate::identities::track(std::mem::take(&mut rec.poses), scene.fps, scene.frames, &cfg.tracking);
    if poses.is_empty() {
        return Err(Error::EmptyScene(format!(
            "{}: every one of the {} identities reconstructed is a ghost (tracking options in src/identities; --keep-ghosts keeps them)",
            scene.name,
            tracked.ghosts.len()
        )));
    }
    (rec.poses, rec.people, rec.tracking) = (poses, tracked.people, tracked);
    rec.timings.push(("tracking", clock.elapsed().as_secs_f64()));
    Ok(rec)
}

/// Nothing to reconstruct, and why: no detection at all, none with a joint of positive
/// confidence (scores of 0 or less read as not seen), or no frame where two cameras see one.
pub fn no_person(scene: &Scene) -> Error {
    let all: Vec<&crate::input::scene::Detection2D> = scene.detections.iter().flatten().flatten().collect();
    let seen = all.iter().filter(|d| d.joints.iter().any(|j| j[2] > 0.0)).count();
    let why = if all.is_empty() {
        "no camera has a detection in any frame (a person whose keypoints all have confidence 0 or less is read as not seen)".to_string()
    } else if seen == 0 {
        format!("none of its {} detections has a joint of positive confidence (scores of 0 or less are read as not seen)", all.len())
    } else {
        format!("{seen} detections, but no frame where two or more cameras see one person")
    };
    Error::EmptyScene(format!("{}: no person is seen by two or more cameras in any of its {} frames: {why}", scene.name, scene.frames))
}

/// Overlapping windows (see `reconstruct`), identities carried across them.
fn reconstruct_windows(scene: &Scene, cfg: &Config, spans: &[(usize, usize)], engine: &mut dyn Engine, progress: &mut dyn FnMut(Progress)) -> Result<Reconstruction> {
    let per_window = cfg.steps_per_window();
    let o = cfg.overlap();
    let (first, n) = (scene.first_frame, scene.frames);
    let mut out = Reconstruction { poses: Vec::new(), people: 0, chosen: Vec::new(), timings: Vec::new(), backend: engine.backend(), tracking: Default::default() };
    let windows = spans.len();
    // Poses of the previous window on the frames it shares with the next, by global id.
    let mut prev_tail: Vec<PoseFrame> = Vec::new();
    for (k, &(s0, s1)) in spans.iter().enumerate() {
        let sub = scene.select_frames(first + s0, first + s1 - 1)?;
        let mut report = |done: u64| progress(Progress { done: k as u64 * per_window + done, total: windows as u64 * per_window, window: k, windows });
        let rec = match reconstruct_window(&sub, cfg, engine, &mut report) {
            Ok(r) => r,
            Err(Error::EmptyScene(_)) => {
                prev_tail.clear();
                continue;
            }
            Err(e) => return Err(e),
        };
        for (i, (name, t)) in rec.timings.iter().enumerate() {
            match out.timings.get_mut(i) {
                Some(slot) => slot.1 += t,
                None => out.timings.push((name, *t)),
            }
        }
        // Window-local person -> global id, greedy by mean joint distance on shared frames.
        let ids = crate::identities::carry(&prev_tail, &rec.poses, &mut out.people);
        let keep_from = if k == 0 { 0 } else { s0 + o / 2 };
        let keep_to = if k + 1 == windows { n } else { spans[k + 1].0 + o / 2 };
        for p in &rec.poses {
            let rel = p.frame - first;
            if rel >= keep_from && rel < keep_to {
                out.poses.push(PoseFrame { person: ids[&p.person], ..p.clone() });
            }
        }
        let next_start = spans.get(k + 1).map_or(usize::MAX, |s| first + s.0);
        prev_tail = rec.poses.iter().filter(|p| p.frame >= next_start).map(|p| PoseFrame { person: ids[&p.person], ..p.clone() }).collect();
        out.chosen.extend(rec.chosen);
    }
    if out.poses.is_empty() {
        return Err(no_person(scene));
    }
    out.poses.sort_by_key(|p| (p.frame, p.person));
    Ok(out)
}

/// Positions are rounded to 0.1 mm: the estimate weighs beliefs, in which the engines may
/// differ in the last bits; what a user reads (and the bytes of poses.json) should not.
fn to_tenth_mm(x: f32) -> f32 {
    ((x as f64 * 1e4).round() / 1e4) as f32
}

/// Seconds per stage, in pipeline order.
struct Laps {
    clock: Instant,
    laps: Vec<(&'static str, f64)>,
}

impl Laps {
    fn new() -> Laps {
        Laps { clock: Instant::now(), laps: Vec::new() }
    }
    fn lap(&mut self, name: &'static str) {
        self.add(name, self.clock.elapsed().as_secs_f64());
        self.clock = Instant::now();
    }
    /// A stage timed again (people solved twice) adds to its lap.
    fn add(&mut self, name: &'static str, t: f64) {
        match self.laps.iter_mut().find(|(n, _)| *n == name) {
            Some(lap) => lap.1 += t,
            None => self.laps.push((name, t)),
        }
    }
}

/// Which variables count towards the bone lengths (`Window::limb_bones`).
#[derive(Clone, Copy)]
enum Reliable {
    /// Those whose best hypothesis has a data term (the mean heat-map value over the cameras)
    /// of at least this.
    DataTerm(f32),
    /// Those with at least this belief mass near their best hypothesis.
    Mass(f32),
}

const RELIABLE_DATA_TERM: Reliable = Reliable::DataTerm(0.5);
const RELIABLE_BELIEF: Reliable = Reliable::Mass(0.5);

/// Where `Window::solve` lets an observer look at the engine's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Checkpoint {
    /// The data term is done (`Engine::read_unary`).
    DataTerm,
    /// BP is done (`Engine::read_beliefs`).
    Bp,
}

/// One window's problem, everything the engines need but the heat maps, which are streamed
/// in chunks: the association, the hypotheses, and the factor graph.
pub struct Window {
    pub pfs: Vec<PersonFrame>,
    /// The views that saw each joint (`evidence`).
    pub views: JointViews,
    pub graph: Graph,
    pub positions: Vec<[f32; 4]>,
    chunks: Vec<(usize, usize)>,
    /// The heat maps, when the window is one chunk (rendered or decoded once, not twice).
    kept: Option<HeatMaps>,
    laps: Laps,
    /// The world's up (`world_up`), found before the floor's check.
    up: Option<crate::output::up::Up>,
}

/// What an engine chose for a window: the chosen hypothesis of every variable and its
/// estimate (x, y, z, confidence).
pub struct Solved {
    pub chosen: Vec<u32>,
    pub estimate: Vec<[f32; 4]>,
}

/// The world's up: what keeps an ankle one view saw below its knee (`LimbBone`) and every joint
/// above the floor (`evidence::check_floor`). Given, or detected (`up::detect`) from the joints
/// two or more views triangulated, before any is estimated; None where nothing was given and no
/// torso was triangulated.
fn world_up(pfs: &[PersonFrame], views: &JointViews, choice: crate::output::up::UpChoice) -> Option<crate::output::up::Up> {
    if let crate::output::up::UpChoice::Axis(a) = choice {
        return Some(crate::output::up::Up::given(a));
    }
    let poses: Vec<PoseFrame> = pfs
        .iter()
        .enumerate()
        .map(|(i, pf)| {
            let joints = std::array::from_fn(|j| match views.points[i * NUM_JOINTS + j] {
                Some(p) => [p.x as f32, p.y as f32, p.z as f32, 1.0],
                None => [f32::NAN, f32::NAN, f32::NAN, 0.0],
            });
            PoseFrame { person: pf.person, frame: pf.frame, joints, views: [0; NUM_JOINTS] }
        })
        .collect();
    crate::output::up::detect(&poses)
}

impl Window {
    /// Association and hypotheses for `scene` (one window); `None` when no person is seen by
    /// two cameras.
    pub fn prepare(scene: &Scene, cfg: &Config) -> Result<Option<Window>> {
        let mut laps = Laps::new();
        let pfs = associate(scene, &cfg.association);
        laps.lap("association");
        if pfs.is_empty() {
            return Ok(None);
        }
        // Heat maps a chunk of frames at a time (rendered from keypoints, or decoded), once for
        // the hypotheses and once for the data term, so that memory follows the chunk.
        let chunk = if cfg.chunk_frames == 0 { DEFAULT_CHUNK_FRAMES } else { cfg.chunk_frames };
        let m = cfg.hypotheses.m;
        let graph = Graph::build(&pfs, scene.frames, m, cfg.crf.factors);
        let chunks = schedule::chunks(scene.frames, chunk);
        let pf_range = |f0: usize, f1: usize| graph.frame_vars[f0] / NUM_JOINTS..graph.frame_vars[f1] / NUM_JOINTS;
        let mut positions = vec![[0.0f32; 4]; pfs.len() * NUM_JOINTS * m];
        let mut views = crate::evidence::joint_views(scene, &pfs);
        let weak = crate::evidence::check_weak_pairs(scene, &pfs, &mut views);
        let cleared = crate::evidence::check_bones(scene, &pfs, &mut views);
        let out_of_reach = crate::evidence::check_reach(scene, &pfs, &mut views);
        let up = world_up(&pfs, &views, cfg.up);
        let below_floor = up.as_ref().and_then(|u| u.floor).map_or(0, |n| crate::evidence::check_floor(&pfs, &mut views, glam::DVec3::from(n)));
        if weak + cleared + out_of_reach + below_floor > 0 {
            log::debug!(
                "{weak} joints that two weak views disagree on, {cleared} joints that two disagreeing views placed off the person's bone lengths, {out_of_reach} joints placed out of their limb's or bone's reach, {below_floor} joints placed below the floor, left to the skeleton and temporal terms (frames {}..{})",
                scene.first_frame,
                scene.first_frame + scene.frames - 1
            );
        }
        let predicted = hypotheses::predict(scene, &pfs, &views);
        let mut kept = None;
        let (mut dropped, mut seen) = (vec![0; scene.cameras.len()], vec![0; scene.cameras.len()]);
        for &(f0, f1) in &chunks {
            let r = pf_range(f0, f1);
            if r.is_empty() {
                continue;
            }
            let heat = scene.heat_chunk(f0, f1 - f0)?;
            if !matches!(scene.evidence, crate::input::scene::Evidence::Keypoints(_)) {
                crate::evidence::drop_empty_views(&mut views, scene, &pfs[r.clone()], r.start, &heat, f0, &mut dropped, &mut seen);
            }
            let vars = r.start * NUM_JOINTS..r.end * NUM_JOINTS;
            hypotheses::generate_into(scene, &heat, &pfs[r.clone()], &views.cameras[vars.clone()], &predicted[vars.clone()], &cfg.hypotheses, &mut positions[vars.start * m..vars.end * m]);
            if chunks.len() == 1 {
                kept = Some(heat);
            }
        }
        for (c, (&d, &n)) in dropped.iter().zip(&seen).enumerate().filter(|(_, (d, _))| **d > 0) {
            log::warn!(
                "camera {}: {d} of {n} detected joints have an empty heat map there (below {}), left out of the data term; frames {}..{}",
                scene.cameras[c].name,
                crate::evidence::EMPTY_MAP,
                scene.first_frame,
                scene.first_frame + scene.frames - 1
            );
        }
        laps.lap("hypotheses");
        Ok(Some(Window { pfs, views, graph, positions, chunks, kept, laps, up }))
    }

    /// Data term, BP and argmax on `engine`; `step_done(n)` after step n (1: the data term,
    /// then one per BP iteration), `observe` at each checkpoint.
    pub fn solve(
        &mut self,
        scene: &Scene,
        cfg: &Config,
        engine: &mut dyn Engine,
        step_done: &mut dyn FnMut(u64),
        observe: &mut dyn FnMut(Checkpoint, &mut dyn Engine) -> Result<()>,
    ) -> Result<Solved> {
        let cameras: Vec<_> = scene.cameras.iter().map(|c| c.gpu()).collect();
        let inputs = engine_inputs(scene, &self.pfs, &self.views)?;
        let graph = &self.graph;
        engine.prepare(&Problem {
            graph,
            positions: &self.positions,
            cameras: &cameras,
            maps: &inputs.maps,
            pf_frames: &inputs.pf_frames,
            joint_cams: &inputs.joint_cams,
            params: &cfg.crf,
        })?;
        // The kept chunk is used once: a window solved again renders (or decodes) it again.
        let mut kept = self.kept.take();
        schedule::data_term(engine, graph, &self.chunks, |f0, n| kept.take().map_or_else(|| scene.heat_chunk(f0, n), Ok))?;
        engine.finish()?;
        self.laps.lap("data_term");
        step_done(1);
        observe(Checkpoint::DataTerm, engine)?;
        self.laps.clock = Instant::now();

        // The bones' shapes: lengths from the data term's best hypotheses first, then from the
        // beliefs after each iteration but the last, as BP sharpens them.
        let limbs = !graph.limb.is_empty();
        let up = self.up.as_ref().map(|u| glam::DVec3::from(u.axis));
        if limbs {
            let unary = engine.read_unary()?;
            engine.set_limb_bones(&self.limb_bones(&unary, cfg, RELIABLE_DATA_TERM, up))?;
        }
        let iterations = cfg.crf.iterations;
        schedule::belief_propagation_with(engine, graph, &cfg.crf, &mut |it, e| {
            if limbs && it < iterations {
                let beliefs = e.read_beliefs()?;
                e.set_limb_bones(&self.limb_bones(&beliefs, cfg, RELIABLE_BELIEF, up))?;
            }
            step_done(1 + it as u64);
            Ok(())
        })?;
        engine.finish()?;
        self.laps.lap("bp");
        observe(Checkpoint::Bp, engine)?;
        self.laps.clock = Instant::now();

        let (chosen, estimate) = engine.argmax()?;
        self.laps.lap("argmax");
        Ok(Solved { chosen, estimate })
    }

    /// Each limb factor's shape (`LimbBone`) from a log distribution over every variable's
    /// hypotheses (the data term or the beliefs): a variable is placed at its most likely
    /// hypothesis, and counts towards its person's bone lengths where two or more views saw it
    /// and the distribution's mass within `CONFIDENCE_RADIUS_M` of it is at least `reliable`
    /// (for the data term, normalised first). A joint one view saw is placed along that view's rays by
    /// the priors, the limb factors among them: its beliefs are sharp, but counting it would
    /// let the lengths follow where the priors put it (on the Panoptic clip, a man's ankles
    /// seen only from overhead held at the point of the ray nearest the knee, shins 0.28 m).
    /// The shins' rise term (`CrfParams::shin_rise_coef`) where `up` is known. The cap
    /// (`CrfParams::limb_cap_nats`) as `crf::limb_cap` gives it.
    fn limb_bones(&self, logs: &[f32], cfg: &Config, reliable: Reliable, up: Option<glam::DVec3>) -> Vec<LimbBone> {
        let m = self.graph.m;
        let r2 = crate::bp::types::CONFIDENCE_RADIUS_M * crate::bp::types::CONFIDENCE_RADIUS_M;
        let (mut points, mut ok) = (Vec::with_capacity(self.graph.num_vars), Vec::with_capacity(self.graph.num_vars));
        for v in 0..self.graph.num_vars {
            let row = &logs[v * m..(v + 1) * m];
            let best = (0..m).fold(0, |b, k| if row[k] > row[b] { k } else { b });
            let p = self.positions[v * m + best];
            points.push([p[0], p[1], p[2]]);
            ok.push(self.views.count(v) >= 2 && match reliable {
                Reliable::DataTerm(min) => row[best].exp() >= min,
                Reliable::Mass(min) => {
                    let near = (0..m).filter(|&k| {
                        let q = self.positions[v * m + k];
                        (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2) <= r2
                    });
                    near.map(|k| row[k].exp()).sum::<f32>() >= min
                }
            });
        }
        let people = self.pfs.iter().map(|p| p.person + 1).max().unwrap_or(0);
        let lengths = crate::model::skeleton::lengths(&self.pfs, people, &points, &ok);
        // Each bone's coef and rise term, once; each factor adds its person's length.
        let k = cfg.crf.shin_rise_coef.sqrt() as f64;
        let shape = crate::model::skeleton::BONES.map(|b| {
            let (rise, rise_margin) = match up {
                Some(u) if matches!(b.b, crate::model::body::R_ANKLE | crate::model::body::L_ANKLE) => ((u * k).as_vec3().extend(0.0).to_array(), (k * crate::crf::SHIN_RISE_MARGIN_M) as f32),
                _ => ([0.0; 4], 0.0),
            };
            LimbBone { length: 0.0, coef: cfg.crf.limb_coef(&b), rise_margin, cap: cfg.crf.limb_cap_nats, rise }
        });
        let views = |v: u32| self.views.count(v as usize);
        self.graph
            .limb_bone
            .iter()
            .zip(&self.graph.limb)
            .map(|(&i, f)| {
                let k = i as usize % crate::model::skeleton::NUM_BONES;
                let cap = crate::crf::limb_cap(&crate::model::skeleton::BONES[k], views(f[0]), views(f[1]), cfg.crf.limb_cap_nats);
                LimbBone { length: lengths[i as usize], cap, ..shape[k] }
            })
            .collect()
    }

    /// The variables two or more views saw at an end of a limb bone that the `chosen`
    /// hypotheses put outside `USUAL_RANGE` of the person's length. The chosen hypotheses, not
    /// the estimate: both engines choose the same ones, so both redraw the same joints.
    fn stretched_joints(&self, chosen: &[u32]) -> Vec<usize> {
        use crate::model::skeleton::{BONES, BoneKind, NUM_BONES};
        let lengths = self.views.bone_lengths(&self.pfs);
        let range = crate::eval::motion::USUAL_RANGE as f32;
        let m = self.graph.m;
        let mut out = Vec::new();
        for (i, pf) in self.pfs.iter().enumerate() {
            for (k, b) in BONES.iter().enumerate().filter(|(_, b)| b.kind == BoneKind::Limb) {
                let l = lengths[pf.person * NUM_BONES + k];
                let (va, vb) = (i * NUM_JOINTS + b.a, i * NUM_JOINTS + b.b);
                let (pa, pb) = (self.positions[va * m + chosen[va] as usize], self.positions[vb * m + chosen[vb] as usize]);
                let d = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
                let outside = l > 0.0 && (d > range * l || d * range < l);
                if !outside {
                    continue;
                }
                out.extend([va, vb].into_iter().filter(|&v| self.views.count(v) >= 2));
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The window's problem for `people` (sorted) alone, and the person-frame of the window
    /// that each of its person-frames is. No factor joins two people, so their BP is the same
    /// without the others.
    fn of_people(&self, people: &[usize], cfg: &Config) -> (Window, Vec<usize>) {
        let pf_of: Vec<usize> = (0..self.pfs.len()).filter(|&i| people.binary_search(&self.pfs[i].person).is_ok()).collect();
        let vars = |i: &usize| *i * NUM_JOINTS..(*i + 1) * NUM_JOINTS;
        let m = self.graph.m;
        let pfs: Vec<PersonFrame> = pf_of.iter().map(|&i| self.pfs[i].clone()).collect();
        let views = JointViews {
            cameras: pf_of.iter().flat_map(|i| self.views.cameras[vars(i)].iter().copied()).collect(),
            points: pf_of.iter().flat_map(|i| self.views.points[vars(i)].iter().copied()).collect(),
        };
        let positions = pf_of.iter().flat_map(|i| self.positions[vars(i).start * m..vars(i).end * m].iter().copied()).collect();
        let graph = Graph::build(&pfs, self.graph.frame_vars.len() - 1, m, cfg.crf.factors);
        let window = Window { pfs, views, graph, positions, chunks: self.chunks.clone(), kept: None, laps: Laps::new(), up: self.up.clone() };
        (window, pf_of)
    }

    /// Each of `vars` (sorted) drawn again as a joint fewer than two views saw is: half of its
    /// hypotheses from its views, half about its prediction from the frames around
    /// (`hypotheses::predict`, its own triangulation left out).
    fn redraw_about_predictions(&mut self, scene: &Scene, cfg: &Config, vars: &[usize]) -> Result<()> {
        let m = cfg.hypotheses.m;
        let mut without = self.views.clone();
        for &v in vars {
            without.points[v] = None;
        }
        let predicted = hypotheses::predict(scene, &self.pfs, &without);
        let mut drawn = vec![[0.0f32; 4]; NUM_JOINTS * m];
        for &(f0, f1) in &self.chunks {
            let here: Vec<usize> = vars.iter().copied().filter(|&v| (f0..f1).contains(&self.pfs[v / NUM_JOINTS].frame)).collect();
            if here.is_empty() {
                continue;
            }
            let heat = scene.heat_chunk(f0, f1 - f0)?;
            for pf_vars in here.chunk_by(|a, b| a / NUM_JOINTS == b / NUM_JOINTS) {
                let i = pf_vars[0] / NUM_JOINTS;
                let all = i * NUM_JOINTS..(i + 1) * NUM_JOINTS;
                hypotheses::generate_into(scene, &heat, &self.pfs[i..i + 1], &self.views.cameras[all.clone()], &predicted[all.clone()], &cfg.hypotheses, &mut drawn);
                for &v in pf_vars {
                    let j = v - all.start;
                    self.positions[v * m..(v + 1) * m].copy_from_slice(&drawn[j * m..(j + 1) * m]);
                }
            }
        }
        Ok(())
    }

    /// The poses of `estimate`, the head joints as the datasets annotate them (`head`),
    /// positions rounded to 0.1 mm, absolute frame numbers. A joint's confidence is its belief
    /// mass near the estimate, scaled by the views that saw it (`evidence`): a joint no camera
    /// saw has its position from the skeleton and temporal terms alone, and confidence 0.
    pub fn poses(&self, scene: &Scene, estimate: &[[f32; 4]]) -> Vec<PoseFrame> {
        self.pfs
            .iter()
            .enumerate()
            .map(|(i, pf)| {
                let mut joints: [[f32; 4]; NUM_JOINTS] = std::array::from_fn(|j| estimate[i * NUM_JOINTS + j]);
                for (j, joint) in joints.iter_mut().enumerate() {
                    joint[3] *= (self.views.count(i * NUM_JOINTS + j) as f32 / VIEWS_FOR_FULL_CONFIDENCE).min(1.0);
                }
                crate::head::to_annotated(&mut joints);
                let joints = joints.map(|[x, y, z, c]| [to_tenth_mm(x), to_tenth_mm(y), to_tenth_mm(z), c]);
                let views = std::array::from_fn(|j| self.views.count(i * NUM_JOINTS + j) as u8);
                PoseFrame { person: pf.person, frame: scene.first_frame + pf.frame, joints, views }
            })
            .collect()
    }
}

/// A joint seen in fewer views has its confidence scaled by views / this: two views
/// triangulate it, one leaves its depth to the priors.
const VIEWS_FOR_FULL_CONFIDENCE: f32 = 2.0;

/// One window; `step_done(n)` after its n-th step (1: hypotheses and data term, then one per BP
/// iteration).
fn reconstruct_window(scene: &Scene, cfg: &Config, engine: &mut dyn Engine, step_done: &mut dyn FnMut(u64)) -> Result<Reconstruction> {
    let Some(mut window) = Window::prepare(scene, cfg)? else { return Err(no_person(scene)) };
    let mut solved = window.solve(scene, cfg, engine, step_done, &mut |_, _| Ok(()))?;
    // A limb bone out of its usual range where a joint's views agree on something else: the
    // hypotheses held no alternative, so its people are solved again with one.
    let stretched = window.stretched_joints(&solved.chosen);
    if !stretched.is_empty() {
        log::debug!(
            "{} joints at an end of a bone out of its usual range drawn again, half about their predictions; their people solved again (frames {}..{})",
            stretched.len(),
            scene.first_frame,
            scene.first_frame + scene.frames - 1
        );
        let mut people: Vec<usize> = stretched.iter().map(|&v| window.pfs[v / NUM_JOINTS].person).collect();
        people.sort_unstable();
        people.dedup();
        let (mut theirs, pf_of) = window.of_people(&people, cfg);
        // The stretched variables as the people's own window numbers them (both in pf order).
        let sub_vars: Vec<usize> = stretched.iter().map(|&v| pf_of.binary_search(&(v / NUM_JOINTS)).unwrap() * NUM_JOINTS + v % NUM_JOINTS).collect();
        theirs.redraw_about_predictions(scene, cfg, &sub_vars)?;
        let again = theirs.solve(scene, cfg, engine, &mut |_| {}, &mut |_, _| Ok(()))?;
        for (k, &i) in pf_of.iter().enumerate() {
            let (to, from) = (i * NUM_JOINTS..(i + 1) * NUM_JOINTS, k * NUM_JOINTS..(k + 1) * NUM_JOINTS);
            solved.chosen[to.clone()].copy_from_slice(&again.chosen[from.clone()]);
            solved.estimate[to].copy_from_slice(&again.estimate[from]);
        }
        for &(name, t) in &theirs.laps.laps {
            window.laps.add(name, t);
        }
    }
    let people = window.pfs.iter().map(|p| p.person).max().map_or(0, |p| p + 1);
    let poses = window.poses(scene, &solved.estimate);
    Ok(Reconstruction { poses, people, chosen: solved.chosen, timings: window.laps.laps, backend: engine.backend(), tracking: Default::default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No factor joins two people: the people of a window solved on their own choose what the
    /// whole window chose for them (what solving only the people with a stretched limb again
    /// rests on).
    #[test]
    fn people_solved_alone_choose_as_in_the_whole_window() {
        let scene = crate::input::synth::generate(&crate::input::synth::SynthConfig { people: 3, cameras: 3, frames: 12, seed: 2, ..Default::default() });
        let cfg = Config::default();
        let mut engine = crate::bp::cpu::CpuEngine::new();
        let mut window = Window::prepare(&scene, &cfg).unwrap().unwrap();
        let all = window.solve(&scene, &cfg, &mut engine, &mut |_| {}, &mut |_, _| Ok(())).unwrap();
        let people: Vec<usize> = (0..window.pfs.iter().map(|p| p.person + 1).max().unwrap()).collect();
        assert!(people.len() >= 3);
        for some in [&people[..1], &people[1..]] {
            let (mut theirs, pf_of) = window.of_people(some, &cfg);
            assert!(!pf_of.is_empty() && pf_of.len() < window.pfs.len());
            let alone = theirs.solve(&scene, &cfg, &mut engine, &mut |_| {}, &mut |_, _| Ok(())).unwrap();
            for (k, &i) in pf_of.iter().enumerate() {
                let (a, b) = (&alone.chosen[k * NUM_JOINTS..(k + 1) * NUM_JOINTS], &all.chosen[i * NUM_JOINTS..(i + 1) * NUM_JOINTS]);
                assert_eq!(a, b, "person {} frame {}", window.pfs[i].person, window.pfs[i].frame);
                assert_eq!(&alone.estimate[k * NUM_JOINTS..(k + 1) * NUM_JOINTS], &all.estimate[i * NUM_JOINTS..(i + 1) * NUM_JOINTS]);
            }
        }
    }
}
