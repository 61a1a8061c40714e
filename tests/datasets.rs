//! The evaluation datasets of `shared/datasets`: regression guards on the scores reached, the
//! ablation order, and clear errors on malformed input.

mod common;

use posefuse::crf::Factors;
use posefuse::eval::score;
use std::path::{Path, PathBuf};

fn run(scene: &posefuse::Scene, factors: Factors) -> Vec<posefuse::pipeline::PoseFrame> {
    let mut cfg = posefuse::Config::default();
    cfg.crf.factors = factors;
    posefuse::reconstruct(scene, &cfg, &mut posefuse::bp::cpu::CpuEngine::new()).unwrap().poses
}

/// Shelf 300-449 with default options: mean-endpoint PCP averaged over actors, measured 96.67
/// (paper: 88.92); guarded within a point. Table II's order: the temporal term earns its
/// place, the collision term changes little.
#[test]
fn shelf_scores_and_ablation_order() {
    let Some(dir) = common::shared("datasets/shelf") else { return };
    let scene = posefuse::datasets::shelf(&dir, None, None).unwrap();
    let gt = scene.gt.clone().unwrap();
    let range = (300, 449);
    let all = score(&gt, &run(&scene, Factors::All), range, 0.10).fixed;
    assert!((all.mean_endpoint_average - 96.67).abs() <= 1.0, "Shelf mean-endpoint PCP {}", all.mean_endpoint_average);
    assert!(all.mean_endpoint_average > 88.92);
    assert!((all.strict_average - 95.44).abs() <= 1.0, "Shelf strict PCP {}", all.strict_average);
    let data_only = score(&gt, &run(&scene, Factors::Data), range, 0.10).fixed.mean_endpoint_average;
    let collision = score(&gt, &run(&scene, Factors::Collision), range, 0.10).fixed.mean_endpoint_average;
    let temporal = score(&gt, &run(&scene, Factors::Temporal), range, 0.10).fixed.mean_endpoint_average;
    assert!(temporal > data_only + 1.0, "temporal {temporal} vs data {data_only}");
    assert!(collision >= data_only - 0.01 && collision < temporal, "collision {collision}");
    assert!(all.mean_endpoint_average >= temporal - 0.01, "all {} vs temporal {temporal}", all.mean_endpoint_average);
}

/// Campus with simulated evidence (seed 1): measured 95.73 mean-endpoint; guarded within a point.
#[test]
fn campus_simulated_scores() {
    let Some(dir) = common::shared("datasets/campus") else { return };
    let scene = posefuse::datasets::campus_simulated(&dir, None, None, 1).unwrap();
    assert!(scene.name.contains("SIMULATED"));
    let gt = scene.gt.clone().unwrap();
    let e = score(&gt, &run(&scene, Factors::All), (350, 750), 0.0).fixed;
    assert!((e.mean_endpoint_average - 95.73).abs() <= 1.0, "Campus (simulated) mean-endpoint PCP {}", e.mean_endpoint_average);
    assert_eq!(e.actors.len(), 3);
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-data-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn malformed_shelf_inputs_give_clear_errors() {
    let Some(dir) = common::shared("datasets/shelf") else { return };
    // Truncated detections: the copy keeps the calibration, cuts the detections in half.
    let t = tmp("trunc");
    for f in ["calibration_shelf.json", "shelf_gt3d_dev.json"] {
        std::fs::copy(dir.join(f), t.join(f)).unwrap();
    }
    let bytes = std::fs::read(dir.join("shelf_detections_body25.json.gz")).unwrap();
    std::fs::write(t.join("shelf_detections_body25.json.gz"), &bytes[..bytes.len() / 2]).unwrap();
    let err = posefuse::datasets::shelf(&t, None, None).err().unwrap().to_string();
    assert!(err.contains("shelf_detections_body25.json.gz"), "{err}");

    // A camera missing from the calibration.
    let mut calib: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("calibration_shelf.json")).unwrap()).unwrap();
    calib.as_object_mut().unwrap().remove("4");
    let c = t.join("four_cameras.json");
    std::fs::write(&c, calib.to_string()).unwrap();
    let err = posefuse::datasets::shelf(&dir, Some(&c), None).err().unwrap().to_string();
    assert!(err.contains("5 cameras") && err.contains("has 4"), "{err}");

    // A calibration whose R is no rotation.
    calib = serde_json::from_str(&std::fs::read_to_string(dir.join("calibration_shelf.json")).unwrap()).unwrap();
    calib["2"]["R"][0][0] = serde_json::json!(5.0);
    std::fs::write(&c, calib.to_string()).unwrap();
    let err = posefuse::datasets::shelf(&dir, Some(&c), None).err().unwrap().to_string();
    assert!(err.contains("camera 2") && err.contains("not a rotation"), "{err}");
    let _ = std::fs::remove_dir_all(&t);
}

#[test]
fn frames_with_no_people_are_an_empty_result_not_a_panic() {
    use posefuse::io::body25_peaks::{Body25Peaks, PeakFrame};
    let Some(dir) = common::shared("datasets/shelf") else { return };
    let cameras = posefuse::io::calibration::read(&dir.join("calibration_shelf.json"), None).unwrap();
    let empty = PeakFrame { frame: 0, joints: vec![Vec::new(); 25], pafs: vec![Vec::new(); 26] };
    let paf_pairs = vec![[1, 8]; 26];
    let views = (0..cameras.len()).map(|_| (0..4).map(|f| PeakFrame { frame: f, ..empty.clone() }).collect()).collect();
    let peaks = Body25Peaks { paf_pairs, views, first_frame: 0 };
    let scene = posefuse::datasets::body25_scene("empty", cameras, &peaks, Path::new("test")).unwrap();
    let err = posefuse::reconstruct(&scene, &posefuse::Config::default(), &mut posefuse::bp::cpu::CpuEngine::new()).err().unwrap();
    assert!(matches!(err, posefuse::Error::EmptyScene(_)), "{err}");
}

/// The Pose2Sim demo (real BlazePose keypoints, 4 cameras, 60 fps) with default options
/// (temporal sigma scaled to 60 fps). Pose2Sim's unfiltered figures (issue 7): bone standard
/// deviations thigh 22/31, shank 22/35, upper arm 51/116, forearm 204/73 mm (right/left),
/// jitter 8.42 mm. Measured here: every bone below those, longest bone 1.33x its median,
/// jitter 19.8 mm (above Pose2Sim's: the chosen hypotheses are discrete), guarded as measured.
#[test]
fn pose2sim_demo_bones_are_steadier_than_pose2sim_unfiltered() {
    let Some(dir) = common::shared("datasets/pose2sim-demo") else { return };
    let calib = dir.join("calibration/Calib_qualisys.toml");
    let scene = posefuse::datasets::keypoint_scene(&calib, &dir.join("pose"), 60.0, posefuse::datasets::VIDEO_MAP_SCALE, posefuse::datasets::VIDEO_SIGMA_PX).unwrap();
    assert_eq!((scene.cameras.len(), scene.frames()), (4, 100));
    let mut cfg = posefuse::Config::default();
    cfg.crf.temporal_sigma_m *= (25.0f32 / 60.0).powi(2);
    let rec = posefuse::reconstruct(&scene, &cfg, &mut posefuse::bp::cpu::CpuEngine::new()).unwrap();
    assert_eq!(rec.people, 1);
    let m = &posefuse::motion::motion(&rec.poses)[0];
    assert_eq!(m.frames, 100);
    let pose2sim_std = [22.0, 31.0, 22.0, 35.0, 51.0, 116.0, 204.0, 73.0];
    for (b, limit) in m.bones.iter().zip(pose2sim_std) {
        assert!(b.std_mm < limit, "{}: std {} mm, Pose2Sim unfiltered {limit}", b.name, b.std_mm);
        assert!(b.max_over_median < 1.5, "{}: a frame at {}x the median", b.name, b.max_over_median);
    }
    assert!(m.jitter_mm < 22.0, "jitter {} mm", m.jitter_mm);
    let reproj = posefuse::motion::reprojection_error(&scene, &rec.poses, 0.3);
    assert!(reproj < 36.0, "reprojection {reproj} px");
}
