//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::DVec3;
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
