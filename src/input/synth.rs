//! Synthetic scenes, the built-in default input: people with realistic proportions walking
//! and turning on a floor, cameras around them, and a detector model with the faults real 2D
//! detectors have (localisation noise, missed joints, occlusion computed from the geometry,
//! left/right confusion, spurious peaks). Everything is a function of the seed.

use crate::model::body::*;
use crate::model::camera::Camera;
use crate::model::heatmap::MapLayout;
use crate::rng::{self, Stream};
use crate::input::scene::{Detection2D, Evidence, GroundTruth, GtActor, GtFrame, Peaks, Scene};
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    pub people: usize,
    pub cameras: usize,
    pub frames: usize,
    pub fps: f32,
    pub seed: u64,
    pub image: (u32, u32),
    /// Image pixels per heat-map cell.
    pub map_scale: f32,
    /// Gaussian radius of a rendered keypoint, image pixels.
    pub peak_sigma_px: f32,
    /// Detector faults.
    pub noise_px: f64,
    pub miss_rate: f64,
    /// Probability that an occluded joint is missed (else detected with more noise).
    pub occluded_miss_rate: f64,
    /// Per (camera, frame, person, left/right pair): a second peak on the symmetric joint.
    pub lr_ghost_rate: f64,
    /// Per (camera, frame, person, left/right pair): the two sides swapped outright.
    pub lr_swap_rate: f64,
    /// Expected spurious peaks per (camera, frame, joint map).
    pub spurious_rate: f64,
    /// Seconds each person spends out of every view (0: nobody leaves). Person p leaves at a
    /// third of the clip plus p half-absences, so that one person's absence overlaps the next
    /// one's; the ground truth has no pose for them while they are away.
    pub away_s: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            people: 3,
            cameras: 4,
            frames: 60,
            fps: 25.0,
            seed: 1,
            image: (640, 480),
            map_scale: 4.0,
            peak_sigma_px: 6.0,
            noise_px: 3.0,
            miss_rate: 0.04,
            occluded_miss_rate: 0.7,
            lr_ghost_rate: 0.06,
            lr_swap_rate: 0.015,
            spurious_rate: 0.08,
            away_s: 0.0,
        }
    }
}

/// One walker: back and forth along a lane, easing to a stop and turning at each end.
struct Walker {
    height: f64,
    lane_centre: DVec2,
    lane_dir: DVec2,
    half_length: f64,
    walk_time: f64,
    turn_time: f64,
    phase_offset: f64,
    cadence_hz: f64,
}

fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (6.0 * x - 15.0) + 10.0)
}

impl Walker {
    fn new(seed: u64, p: usize, n: usize) -> Walker {
        let mut s = Stream::new(seed, &[0x5741_4c4b, p as u64]);
        let angle = s.range(-0.3, 0.3);
        let lane_dir = DVec2::new(angle.cos(), angle.sin());
        let normal = DVec2::new(-lane_dir.y, lane_dir.x);
        let offset = (p as f64 - (n as f64 - 1.0) / 2.0) * 1.1 + s.range(-0.1, 0.1);
        let half_length = s.range(1.2, 1.8);
        let speed = s.range(1.0, 1.3);
        Walker {
            height: s.range(1.60, 1.90),
            lane_centre: normal * offset + lane_dir * s.range(-0.3, 0.3),
            lane_dir,
            half_length,
            // smootherstep peaks at 1.875x its mean speed
            walk_time: 2.0 * half_length / speed,
            turn_time: s.range(0.6, 1.0),
            phase_offset: s.range(0.0, 20.0),
            cadence_hz: s.range(0.85, 1.0),
        }
    }

    /// Floor position, heading angle and walking speed factor (0 standing .. 1 full stride).
    fn state(&self, t: f64) -> (DVec2, f64, f64) {
        let period = 2.0 * (self.walk_time + self.turn_time);
        let tau = (t + self.phase_offset).rem_euclid(period);
        let base = self.lane_dir.y.atan2(self.lane_dir.x);
        let (w, r) = (self.walk_time, self.turn_time);
        let along = |x: f64| self.lane_centre + self.lane_dir * (-self.half_length + 2.0 * self.half_length * x);
        let speed_factor = |x: f64| (30.0 * x * x * (1.0 - x) * (1.0 - x) / 1.875).clamp(0.0, 1.0);
        if tau < w {
            let x = tau / w;
            (along(smootherstep(x)), base, speed_factor(x))
        } else if tau < w + r {
            let x = (tau - w) / r;
            (along(1.0), base + std::f64::consts::PI * smootherstep(x), 0.0)
        } else if tau < 2.0 * w + r {
            let x = (tau - w - r) / w;
            (along(1.0 - smootherstep(x)), base + std::f64::consts::PI, speed_factor(x))
        } else {
            let x = (tau - 2.0 * w - r) / r;
            (along(0.0), base + std::f64::consts::PI * (1.0 + smootherstep(x)), 0.0)
        }
    }

    /// The 14 joints at time t, metres, world z up.
    fn pose(&self, t: f64) -> [DVec3; NUM_JOINTS] {
        let (pos, heading, a) = self.state(t);
        let h = self.height;
        let f = DVec3::new(heading.cos(), heading.sin(), 0.0);
        let l = DVec3::new(-heading.sin(), heading.cos(), 0.0);
        let z = DVec3::Z;
        let phi = std::f64::consts::TAU * self.cadence_hz * (t + self.phase_offset);
        let stride = 0.25 + 0.75 * a;
        let bob = 0.012 * stride * (2.0 * phi).cos();
        let base = DVec3::new(pos.x, pos.y, 0.0);
        let mut j = [DVec3::ZERO; NUM_JOINTS];
        let (hip_h, hip_w, thigh, shin) = (0.53 * h, 0.05 * h, 0.245 * h, 0.246 * h);
        let (sh_h, sh_w, upper, fore) = (0.818 * h, 0.125 * h, 0.186 * h, 0.146 * h);
        for (side, phase, hip, knee, ankle) in [(-1.0, 0.0, R_HIP, R_KNEE, R_ANKLE), (1.0, std::f64::consts::PI, L_HIP, L_KNEE, L_ANKLE)] {
            let p = phi + phase;
            let theta = stride * 0.38 * p.sin();
            let kappa = 0.08 + stride * 0.65 * p.cos().max(0.0).powf(1.5);
            j[hip] = base + z * (hip_h + bob) + l * (side * hip_w);
            j[knee] = j[hip] + (f * theta.sin() - z * theta.cos()) * thigh;
            j[ankle] = j[knee] + (f * (theta - kappa).sin() - z * (theta - kappa).cos()) * shin;
        }
        for (side, phase, sh, el, wr) in [(-1.0, 0.0, R_SHOULDER, R_ELBOW, R_WRIST), (1.0, std::f64::consts::PI, L_SHOULDER, L_ELBOW, L_WRIST)] {
            let p = phi + phase;
            let psi = -stride * 0.35 * p.sin();
            let eps = 0.25 + stride * 0.2 * (0.5 - 0.5 * p.sin());
            j[sh] = base + z * (sh_h + bob) + l * (side * sh_w);
            j[el] = j[sh] + (f * psi.sin() - z * psi.cos()) * upper + l * (side * 0.02);
            j[wr] = j[el] + (f * (psi + eps).sin() - z * (psi + eps).cos()) * fore;
        }
        j[NECK] = base + z * (0.87 * h + bob) + f * 0.01;
        j[HEAD_TOP] = base + z * (h + bob) + f * 0.03;
        j
    }
}

/// Capsules (segment, radius) that block the view: torso, head and limbs.
fn capsules(p: &[DVec3; NUM_JOINTS]) -> Vec<(DVec3, DVec3, f64, bool)> {
    let mid_hip = (p[R_HIP] + p[L_HIP]) * 0.5;
    let mid_sh = (p[R_SHOULDER] + p[L_SHOULDER]) * 0.5;
    // (a, b, radius, is_torso)
    let mut c = vec![(mid_hip, mid_sh, 0.14, true), (p[NECK], p[HEAD_TOP], 0.09, true)];
    for &(a, b) in &BONES[..8] {
        c.push((p[a], p[b], 0.055, false));
    }
    c
}

fn segment_distance(a0: DVec3, a1: DVec3, b0: DVec3, b1: DVec3) -> f64 {
    // Closest points of two segments (sampled; exact enough for an occlusion model).
    let mut best = f64::MAX;
    for i in 0..=16 {
        let p = a0.lerp(a1, i as f64 / 16.0);
        let d = b1 - b0;
        let t = ((p - b0).dot(d) / d.length_squared().max(1e-12)).clamp(0.0, 1.0);
        best = best.min((p - (b0 + d * t)).length());
    }
    best
}

/// Is joint `j` of person `p` hidden from `eye` by any body (its own torso included)?
fn occluded(eye: DVec3, poses: &[[DVec3; NUM_JOINTS]], p: usize, j: usize) -> bool {
    let target = poses[p][j];
    let dir = (target - eye).normalize();
    let stop = target - dir * 0.08;
    for (q, pose) in poses.iter().enumerate() {
        for (a, b, r, torso) in capsules(pose) {
            if q == p && (!torso || matches!(j, R_HIP | L_HIP | R_SHOULDER | L_SHOULDER | NECK | HEAD_TOP)) {
                continue;
            }
            if segment_distance(eye, stop, a, b) < r {
                return true;
            }
        }
    }
    false
}

/// Cameras on a ring around the floor, looking in at chest height.
fn ring_cameras(n: usize, seed: u64, image: (u32, u32)) -> Vec<Camera> {
    (0..n)
        .map(|c| {
            let mut s = Stream::new(seed, &[0x4341_4d, c as u64]);
            let a = std::f64::consts::TAU * (c as f64 + s.range(-0.12, 0.12)) / n as f64 + 0.4;
            let radius = s.range(5.0, 6.0);
            let eye = DVec3::new(radius * a.cos(), radius * a.sin(), s.range(2.2, 2.9));
            let target = DVec3::new(s.range(-0.3, 0.3), s.range(-0.3, 0.3), 0.9);
            let mut cam = Camera::look_at(&format!("cam{c}"), eye, target, image, s.range(480.0, 540.0));
            cam.cx += s.range(-6.0, 6.0);
            cam.cy += s.range(-6.0, 6.0);
            cam.dist = [s.range(-0.12, -0.04), s.range(0.0, 0.03), s.range(-1e-3, 1e-3), s.range(-1e-3, 1e-3), 0.0];
            cam
        })
        .collect()
}

/// Per-frame peaks `[frame][camera][joint]` and 2D people `[camera][frame]` of the detector model.
pub type Simulated = (Vec<Vec<Vec<Vec<[f32; 3]>>>>, Vec<Vec<Vec<Detection2D>>>);

/// The detector model: what a 2D pose detector reports in each camera for people at `poses`
/// (per frame, the people present), with the faults of `cfg`: localisation noise, missed and
/// occluded joints (occlusion from the geometry), left/right ghosts and swaps, spurious peaks.
/// `frame_keys` seed each frame (absolute frame numbers, so a subrange simulates the same).
/// What a detector sees of the poses: their head joints as `head::to_detected` gives them.
pub fn detected(poses: &[Vec<[DVec3; NUM_JOINTS]>]) -> Vec<Vec<[DVec3; NUM_JOINTS]>> {
    poses.iter().map(|people| people.iter().map(|p| crate::head::detected_points(*p)).collect()).collect()
}

pub fn simulate_detector(cameras: &[Camera], poses: &[Vec<[DVec3; NUM_JOINTS]>], frame_keys: &[usize], cfg: &SynthConfig) -> Simulated {
    let seed = cfg.seed;
    let mut peaks = vec![vec![vec![Vec::new(); NUM_JOINTS]; cameras.len()]; poses.len()];
    let mut detections = vec![vec![Vec::new(); poses.len()]; cameras.len()];
    for (fi, (people, &fk)) in poses.iter().zip(frame_keys).enumerate() {
        let f = fk as u64;
        for (c, cam) in cameras.iter().enumerate() {
            let eye = cam.centre();
            let out = &mut peaks[fi][c];
            for (p, pose) in people.iter().enumerate() {
                let mut s = Stream::new(seed, &[0x4445_54, 0, f, c as u64, p as u64]);
                let mut det = [[0.0f32; 3]; NUM_JOINTS];
                let mut visible = 0;
                for j in 0..NUM_JOINTS {
                    let Some(px) = cam.project(pose[j]).filter(|&q| cam.in_image(q)) else { continue };
                    let occ = occluded(eye, people, p, j);
                    let (noise, score) = if occ {
                        if s.uniform() < cfg.occluded_miss_rate {
                            continue;
                        }
                        (cfg.noise_px * 2.5, s.range(0.2, 0.5))
                    } else {
                        if s.uniform() < cfg.miss_rate {
                            continue;
                        }
                        (cfg.noise_px, s.range(0.6, 0.95))
                    };
                    visible += 1;
                    let q = px + DVec2::new(s.normal(), s.normal()) * noise;
                    if cam.in_image(q) {
                        det[j] = [q.x as f32, q.y as f32, score as f32];
                    }
                }
                if visible < 5 {
                    continue; // the detector does not find a person this hidden
                }
                for (k, &(r, l)) in LR_PAIRS.iter().enumerate() {
                    let u = rng::uniform(seed, &[0x4c52, f, c as u64, p as u64, k as u64]);
                    if u < cfg.lr_swap_rate {
                        det.swap(r, l);
                    } else if u < cfg.lr_swap_rate + cfg.lr_ghost_rate {
                        // A second, weaker peak on each side at the other side's position.
                        for (a, b) in [(r, l), (l, r)] {
                            if det[b][2] > 0.0 {
                                out[a].push([det[b][0], det[b][1], det[b][2] * s.range(0.5, 0.9) as f32]);
                            }
                        }
                    }
                }
                for (j, d) in det.iter().enumerate() {
                    if d[2] > 0.0 {
                        out[j].push(*d);
                    }
                }
                detections[c][fi].push(Detection2D { joints: det });
            }
            for (j, list) in out.iter_mut().enumerate() {
                let mut s = Stream::new(seed, &[0x5350, f, c as u64, j as u64]);
                // Poisson count by inversion on a few terms (the rate is small).
                let u = s.uniform();
                let p0 = (-cfg.spurious_rate).exp();
                let count = if u < p0 { 0 } else if u < p0 * (1.0 + cfg.spurious_rate) { 1 } else { 2 };
                for _ in 0..count {
                    list.push([s.range(0.0, cam.width as f64) as f32, s.range(0.0, cam.height as f64) as f32, s.range(0.3, 0.7) as f32]);
                }
            }
        }
    }
    (peaks, detections)
}

/// Generate a scene. Panics never; invalid sizes are rejected by `SynthConfig::check`.
pub fn generate(cfg: &SynthConfig) -> Scene {
    let seed = cfg.seed;
    let walkers: Vec<Walker> = (0..cfg.people).map(|p| Walker::new(seed, p, cfg.people)).collect();
    let cameras = ring_cameras(cfg.cameras, seed, cfg.image);
    // Per frame, the people present (those away are in no view and occlude nothing).
    let present: Vec<Vec<usize>> = (0..cfg.frames).map(|f| (0..cfg.people).filter(|&p| !cfg.away(p).contains(&f)).collect()).collect();
    let poses: Vec<Vec<[DVec3; NUM_JOINTS]>> = present.iter().enumerate().map(|(f, ps)| ps.iter().map(|&p| walkers[p].pose(f as f64 / cfg.fps as f64)).collect()).collect();
    let gt = GroundTruth {
        frames: poses
            .iter()
            .zip(&present)
            .enumerate()
            .map(|(f, (ps, ids))| GtFrame { frame: f, actors: ps.iter().zip(ids).map(|(p, &id)| GtActor { id, joints_m: p.map(|v| v.to_array()) }).collect() })
            .collect(),
    };
    let keys: Vec<usize> = (0..cfg.frames).collect();
    let (peaks, detections) = simulate_detector(&cameras, &detected(&poses), &keys, cfg);
    let layout = MapLayout::for_image(cfg.image.0, cfg.image.1, cfg.map_scale);
    let mut scene = Scene {
        name: format!("synthetic (seed {seed}, {} people, {} cameras, {} frames)", cfg.people, cfg.cameras, cfg.frames),
        cameras,
        fps: cfg.fps,
        first_frame: 0,
        frames: cfg.frames,
        layouts: vec![layout; cfg.cameras],
        evidence: Evidence::Keypoints(Peaks { sigma_px: cfg.peak_sigma_px, peaks }),
        detections,
        gt: Some(gt),
    };
    // The built-in scene carries dense maps, as a heat-map detector gives them; a clip whose
    // maps would pass 1 GiB keeps its peaks and renders them a chunk at a time.
    if scene.frame_stride() * cfg.frames * 4 <= 1 << 30 {
        scene.evidence = Evidence::Maps(scene.heat_chunk(0, cfg.frames).expect("rendering keypoints cannot fail"));
    }
    scene
}

/// The built-in scene's longest clip, two hours at 25 fps: its evidence and output take about
/// 10 KB a frame beside the window's memory (90,000 frames peaked at 1.08 GB), so a mistyped
/// length is refused before it fills the machine.
pub const MAX_FRAMES: usize = 180_000;

impl SynthConfig {
    /// The frames [first, last) person `p` is away (`away_s`); empty when nobody leaves.
    pub fn away(&self, p: usize) -> std::ops::Range<usize> {
        if self.away_s <= 0.0 {
            return 0..0;
        }
        let fps = self.fps as f64;
        let start = (self.frames as f64 / 3.0 + p as f64 * self.away_s * fps / 2.0).round() as usize;
        start..start + (self.away_s * fps).round() as usize
    }

    pub fn check(&self) -> Result<(), crate::error::Error> {
        let bad = |m: &str| Err(crate::error::Error::Config(m.to_string()));
        if !(1..=8).contains(&self.people) {
            return bad("--people must be between 1 and 8");
        }
        if !(2..=16).contains(&self.cameras) {
            return bad("--cameras must be between 2 and 16");
        }
        if !(1..=MAX_FRAMES).contains(&self.frames) {
            return Err(crate::error::Error::Config(format!("--frames must be between 1 and {MAX_FRAMES}, got {}", self.frames)));
        }
        if !(self.away_s >= 0.0 && self.away_s.is_finite()) {
            return bad("--away must be a number of seconds, 0 or more");
        }
        let back = self.away(self.people - 1).end;
        if back > self.frames {
            return Err(crate::error::Error::Config(format!(
                "--away {} s does not fit the clip: the last person would come back at frame {back}, after its {} frames",
                self.away_s, self.frames
            )));
        }
        if !(self.map_scale >= 1.0) {
            return bad("the heat-map scale must be at least 1 pixel per cell");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scene_and_faults_are_present() {
        let cfg = SynthConfig { frames: 30, ..Default::default() };
        let (a, b) = (generate(&cfg), generate(&cfg));
        assert_eq!(a.maps().unwrap().data, b.maps().unwrap().data);
        assert_eq!(a.detections, b.detections);
        let c = generate(&SynthConfig { seed: 2, ..cfg.clone() });
        assert_ne!(a.maps().unwrap().data, c.maps().unwrap().data);
        a.validate("synth").unwrap();

        // Faults: some joints missed, and some people not seen by every camera at every frame.
        let dets: Vec<&Detection2D> = a.detections.iter().flatten().flatten().collect();
        let missed = dets.iter().flat_map(|d| d.joints.iter()).filter(|j| j[2] == 0.0).count();
        let total = dets.len() * NUM_JOINTS;
        assert!(missed > total / 50 && missed < total / 3, "{missed} of {total} joints missed");
        assert!(dets.len() <= cfg.frames * cfg.cameras * cfg.people);

        // Noise of several pixels against the projected truth.
        let gt = a.gt.as_ref().unwrap();
        let mut errs = Vec::new();
        for (c, cam) in a.cameras.iter().enumerate() {
            for f in 0..cfg.frames {
                for d in &a.detections[c][f] {
                    for j in 0..NUM_JOINTS {
                        if d.joints[j][2] < 0.6 {
                            continue;
                        }
                        let p = DVec2::new(d.joints[j][0] as f64, d.joints[j][1] as f64);
                        let best = gt.frames[f].actors.iter().filter_map(|act| cam.project(DVec3::from(act.joints_m[j]))).map(|q| (q - p).length()).fold(f64::MAX, f64::min);
                        errs.push(best);
                    }
                }
            }
        }
        errs.sort_by(f64::total_cmp);
        let median = errs[errs.len() / 2];
        assert!(median > 1.5 && median < 8.0, "median 2D error {median} px");
    }

    #[test]
    fn walkers_have_realistic_bones_and_move() {
        let w = Walker::new(5, 0, 3);
        let (p0, p1) = (w.pose(0.0), w.pose(1.0));
        let thigh = (p0[R_HIP] - p0[R_KNEE]).length();
        assert!((thigh - 0.245 * w.height).abs() < 1e-9);
        assert!((p0[HEAD_TOP] - p1[HEAD_TOP]).length() > 0.05 || (p0[R_ANKLE] - p1[R_ANKLE]).length() > 0.05);
        for f in 0..200 {
            let p = w.pose(f as f64 / 25.0);
            assert!(p[R_ANKLE].z > -0.05 && p[L_ANKLE].z > -0.05, "feet below the floor at frame {f}");
            assert!(p[HEAD_TOP].z > 1.5);
        }
    }
}
