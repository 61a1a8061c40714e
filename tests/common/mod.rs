//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::DVec3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use posefuse::bp::cpu::CpuEngine;
use posefuse::crf::Factors;
use posefuse::PoseFrame;
use posefuse::input::synth::{SynthConfig, generate};
use posefuse::{Config, Reconstruction, Scene};

/// A small scene that keeps tests quick: 2 people, 3 cameras.
pub fn small_scene(frames: usize, seed: u64) -> Scene {
    generate(&SynthConfig { people: 2, cameras: 3, frames, seed, ..Default::default() })
}

pub fn config(factors: Factors, m: usize) -> Config {
    let mut c = Config::default();
    c.crf.factors = factors;
    c.hypotheses.m = m;
    c
}

pub fn run_cpu(scene: &Scene, cfg: &Config) -> Reconstruction {
    posefuse::reconstruct(scene, cfg, &mut CpuEngine::new()).expect("reconstruction")
}

/// The estimated pose of ground-truth actor `actor` at `frame` (nearest by MPJPE).
pub fn matched(scene: &Scene, poses: &[PoseFrame], actor: usize, frame: usize) -> ([DVec3; 14], [DVec3; 14]) {
    let gt = scene.gt.as_ref().unwrap().frames.iter().find(|f| f.frame == frame).unwrap();
    let g = gt.actors.iter().find(|a| a.id == actor).unwrap().joints_m.map(DVec3::from);
    let p = poses
        .iter()
        .filter(|p| p.frame == frame)
        .map(|p| p.joints.map(|j| DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64)))
        .min_by(|a, b| {
            let e = |x: &[DVec3; 14]| x.iter().zip(&g).map(|(u, v)| (*u - *v).length()).sum::<f64>();
            e(a).total_cmp(&e(b))
        })
        .expect("a pose at that frame");
    (p, g)
}

/// The GPU engine, or `None` (test skipped) when no adapter exists. With
/// `POSEFUSE_REQUIRE_GPU=1` (as `.ci/run` sets) a missing adapter fails the test instead.
pub fn gpu_engine() -> Option<posefuse::bp::gpu::GpuEngine> {
    match posefuse::bp::gpu::GpuEngine::new() {
        Ok(e) => Some(e),
        Err(e) => {
            if std::env::var("POSEFUSE_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("POSEFUSE_REQUIRE_GPU=1 but the GPU engine is not available: {e}");
            }
            eprintln!("skipping a GPU test: {e}");
            None
        }
    }
}

/// A folder under `../shared`, or `None` (test skipped) when it is missing. With
/// `POSEFUSE_REQUIRE_DATA=1` (as `.ci/run` sets) a missing folder fails the test instead.
pub fn shared(rel: &str) -> Option<std::path::PathBuf> {
    let d = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared").join(rel);
    if d.exists() {
        return Some(d);
    }
    if std::env::var("POSEFUSE_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("POSEFUSE_REQUIRE_DATA=1 but {} is missing", d.display());
    }
    eprintln!("skipping: {} is missing", d.display());
    None
}

/// Waits for `child` (spawned with stderr piped) at most `limit_s` seconds, killing it and
/// failing the test with `what` past that; its exit status and stderr.
pub fn wait_at_most(mut child: std::process::Child, limit_s: u64, what: &str) -> (std::process::ExitStatus, String) {
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed().as_secs() > limit_s {
            child.kill().unwrap();
            panic!("{what}: still running after {limit_s} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (status, err)
}

/// BODY_25 keypoint of joints 0..11 of the 14-joint model, then the neck and the ears.
const BODY25_OF_JOINT: [usize; 12] = [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7];

/// A recording: `root/Calib.toml`, `root/pose/<camera>_json/<camera>_<frame>_keypoints.json`.
pub fn recording(root: &Path) {
    let scene = small_scene(6, 5);
    std::fs::create_dir_all(root).unwrap();
    std::fs::write(root.join("Calib.toml"), posefuse::input::calib_toml::to_string(&scene.cameras)).unwrap();
    for (c, per_frame) in scene.detections.iter().enumerate() {
        let name = &scene.cameras[c].name;
        let dir = root.join(format!("pose/{name}_json"));
        std::fs::create_dir_all(&dir).unwrap();
        for (t, dets) in per_frame.iter().enumerate() {
            let people: Vec<serde_json::Value> = dets
                .iter()
                .map(|d| {
                    let mut kp = vec![[0.0f32; 3]; 25];
                    for (j, &s) in BODY25_OF_JOINT.iter().enumerate() {
                        kp[s] = d.joints[j];
                    }
                    kp[1] = d.joints[posefuse::model::body::NECK];
                    kp[17] = d.joints[posefuse::model::body::HEAD_TOP];
                    kp[18] = d.joints[posefuse::model::body::HEAD_TOP];
                    serde_json::json!({ "pose_keypoints_2d": kp.concat() })
                })
                .collect();
            std::fs::write(dir.join(format!("{name}_{t:012}_keypoints.json")), serde_json::json!({ "people": people }).to_string()).unwrap();
        }
    }
}

/// Every regular file under `dir` with its bytes.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else { return out };
    for e in entries.flatten() {
        let p = e.path();
        let t = e.file_type().unwrap();
        if t.is_dir() {
            out.extend(snapshot(&p));
        } else if t.is_file() {
            out.insert(p.clone(), std::fs::read(&p).unwrap());
        }
    }
    out
}

/// Frames `first..=last` of the shared Panoptic recording (keypoints rendered as maps, 29.97
/// fps), or `None` (test skipped) where the shared data is missing.
pub fn panoptic_clip(first: usize, last: usize) -> Option<Scene> {
    use posefuse::input::datasets::{Maps, VIDEO_MAP_SCALE, VIDEO_SIGMA_PX, keypoint_scene_with_heatmaps};
    let dir = shared("datasets/panoptic-pizza1")?;
    Some(keypoint_scene_with_heatmaps(&dir.join("calibration/Calib.toml"), &dir.join("pose"), &Maps::Keypoints, 29.97, VIDEO_MAP_SCALE, VIDEO_SIGMA_PX, Some((first, last))).unwrap())
}

/// Every limb of every person of `poses` within `USUAL_RANGE` of its median after frame
/// `after` (a clip's first frame has no frames before it to predict from).
pub fn assert_limbs_in_range_after(poses: &[PoseFrame], after: usize) {
    for m in posefuse::eval::motion::motion(poses) {
        for b in &m.bones {
            let outside: Vec<_> = b.outside_frames.iter().filter(|r| r.1 > after).collect();
            assert!(outside.is_empty(), "person {} {}: outside {}x its median in frames {outside:?}", m.person, b.name, posefuse::eval::motion::USUAL_RANGE);
        }
    }
}
