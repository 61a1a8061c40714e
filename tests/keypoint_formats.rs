//! Round trips through the formats users bring: a synthetic scene's cameras written as a
//! Calib.toml and its 2D detections written as OpenPose JSON (BODY_25, COCO-18, BlazePose 33)
//! and MMPose predictions (COCO-17, nested and flat keypoints) read back to the same
//! projections and the same reconstruction whatever the format.

mod common;

use common::*;
use posefuse::body::{HEAD_TOP, L_SHOULDER, R_SHOULDER};
use posefuse::crf::Factors;
use posefuse::io::{calib_toml, calibration};
use serde_json::json;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[derive(Clone, Copy)]
enum Style {
    OpenPose,
    MmposeNested,
    MmposeFlat,
}

/// A format: its name, keypoint count, source keypoint of joints 0..11 (the formats' own
/// published orders, written out here independently of the reader), neck keypoint if any,
/// the ears, and how a frame file is laid out.
struct Format {
    name: &'static str,
    count: usize,
    limbs: [usize; 12],
    neck: Option<usize>,
    ears: [usize; 2],
    style: Style,
}

const FORMATS: [Format; 5] = [
    Format { name: "body25", count: 25, limbs: [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7], neck: Some(1), ears: [17, 18], style: Style::OpenPose },
    Format { name: "coco18", count: 18, limbs: [10, 9, 8, 11, 12, 13, 4, 3, 2, 5, 6, 7], neck: Some(1), ears: [16, 17], style: Style::OpenPose },
    Format { name: "blazepose", count: 33, limbs: [28, 26, 24, 23, 25, 27, 16, 14, 12, 11, 13, 15], neck: None, ears: [8, 7], style: Style::OpenPose },
    Format { name: "coco17", count: 17, limbs: [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9], neck: None, ears: [4, 3], style: Style::MmposeNested },
    Format { name: "coco17flat", count: 17, limbs: [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9], neck: None, ears: [4, 3], style: Style::MmposeFlat },
];

fn write_detections(dir: &Path, scene: &posefuse::Scene, f: &Format) {
    for (c, per_frame) in scene.detections.iter().enumerate() {
        let cdir = dir.join(format!("cam{:02}_json", c + 1));
        std::fs::create_dir_all(&cdir).unwrap();
        for (t, dets) in per_frame.iter().enumerate() {
            let people: Vec<Vec<[f32; 3]>> = dets
                .iter()
                .map(|d| {
                    let mut kp = vec![[0.0f32; 3]; f.count];
                    for (j, &s) in f.limbs.iter().enumerate() {
                        kp[s] = d.joints[j];
                    }
                    if let Some(n) = f.neck {
                        // The formats without a neck read it as the shoulders' midpoint: write
                        // that, so that every format carries the same evidence.
                        let (r, l) = (d.joints[R_SHOULDER], d.joints[L_SHOULDER]);
                        if r[2] >= 0.3 && l[2] >= 0.3 {
                            kp[n] = [(r[0] + l[0]) / 2.0, (r[1] + l[1]) / 2.0, r[2].min(l[2])];
                        }
                    }
                    kp[f.ears[0]] = d.joints[HEAD_TOP];
                    kp[f.ears[1]] = d.joints[HEAD_TOP];
                    kp
                })
                .collect();
            let body = match f.style {
                Style::OpenPose => json!({"version": 1.3, "people": people.iter().map(|kp| json!({"person_id": [-1], "pose_keypoints_2d": kp.concat()})).collect::<Vec<_>>()}),
                Style::MmposeNested => serde_json::Value::Array(
                    people
                        .iter()
                        .map(|kp| {
                            let xy: Vec<[f32; 2]> = kp.iter().map(|k| [k[0], k[1]]).collect();
                            let scores: Vec<f32> = kp.iter().map(|k| k[2]).collect();
                            json!({"keypoints": xy, "keypoint_scores": scores, "bbox": [[0, 0, 1, 1]], "bbox_score": 1.0})
                        })
                        .collect(),
                ),
                Style::MmposeFlat => serde_json::Value::Array(people.iter().map(|kp| json!({"image_id": t, "category_id": 1, "keypoints": kp.concat(), "score": 1.0})).collect()),
            };
            std::fs::write(cdir.join(format!("cam{:02}_{t:012}_keypoints.json", c + 1)), body.to_string()).unwrap();
        }
    }
}

#[test]
fn calib_toml_reproduces_the_projections_distortion_included() {
    let mut scene = small_scene(2, 5);
    // Real lenses: distortion on every camera, all five coefficients.
    for (i, c) in scene.cameras.iter_mut().enumerate() {
        c.dist = [-0.21 + 0.01 * i as f64, 0.08, 0.0012, -0.0007, -0.015];
    }
    let dir = tmp("calib-toml");
    std::fs::write(dir.join("Calib.toml"), calib_toml::to_string(&scene.cameras)).unwrap();
    let back = calibration::read(&dir.join("Calib.toml"), None).unwrap();
    let mut seen = 0;
    for (a, b) in scene.cameras.iter().zip(&back) {
        assert_eq!((&a.name, a.width, a.height, a.dist), (&b.name, b.width, b.height, b.dist));
        for i in 0..216 {
            let p = glam::DVec3::new(-2.5 + (i % 6) as f64, -2.5 + (i / 6 % 6) as f64, 0.35 * (i / 36) as f64);
            match (a.project(p), b.project(p)) {
                (Some(u), Some(v)) => {
                    assert!((u - v).length() < 1e-6, "{}: {p} -> {u} vs {v}", a.name);
                    seen += 1;
                }
                (u, v) => assert_eq!(u.is_some(), v.is_some()),
            }
        }
    }
    assert!(seen > 300, "{seen} points in view");
}

#[test]
fn every_keypoint_format_reads_back_to_the_same_reconstruction() {
    let scene = small_scene(6, 3);
    let root = tmp("keypoint-formats");
    let calib = root.join("Calib.toml");
    std::fs::write(&calib, calib_toml::to_string(&scene.cameras)).unwrap();
    let cfg = config(Factors::All, 16);
    let mut results = Vec::new();
    for f in &FORMATS {
        let dir = root.join(f.name);
        write_detections(&dir, &scene, f);
        let s = posefuse::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).unwrap();
        assert_eq!((s.cameras.len(), s.frames()), (scene.cameras.len(), scene.frames()), "{}", f.name);
        // The limbs come back as written (where their score passes the reader's 0.3).
        for (c, per_frame) in s.detections.iter().enumerate() {
            for (t, dets) in per_frame.iter().enumerate() {
                let orig: Vec<_> = scene.detections[c][t].iter().filter(|d| d.joints.iter().filter(|j| j[2] >= 0.3).count() >= 4).collect();
                assert_eq!(dets.len(), orig.len(), "{}: camera {c}, frame {t}", f.name);
                for (d, o) in dets.iter().zip(orig) {
                    for j in 0..12 {
                        if o.joints[j][2] >= 0.3 {
                            assert_eq!(d.joints[j], o.joints[j], "{}: camera {c}, frame {t}, joint {j}", f.name);
                        }
                    }
                }
            }
        }
        results.push((f.name, s.detections.clone(), run_cpu(&s, &cfg).poses));
    }
    let (first, dets, poses) = &results[0];
    assert!(!poses.is_empty());
    for (name, d, p) in &results[1..] {
        assert_eq!(d, dets, "{name} vs {first}: detections");
        assert_eq!(p, poses, "{name} vs {first}: reconstruction");
    }
}

#[test]
fn malformed_keypoint_files_name_the_file_and_the_person() {
    let scene = small_scene(3, 3);
    let root = tmp("keypoint-bad");
    let calib = root.join("Calib.toml");
    std::fs::write(&calib, calib_toml::to_string(&scene.cameras)).unwrap();
    let dir = root.join("det");
    write_detections(&dir, &scene, &FORMATS[3]);
    let file = dir.join("cam02_json/cam02_000000000001_keypoints.json");
    let good = std::fs::read_to_string(&file).unwrap();
    let cases = [
        (good[..good.len() / 2].to_string(), "invalid JSON"),
        (r#"[{"keypoints": [[1, 2], [3, 4]], "keypoint_scores": [0.9]}]"#.to_string(), "instance 0: 2 keypoints but 1 keypoint_scores"),
        (r#"[{"keypoints": [[1, 2]], "keypoint_scores": [0.9]}]"#.to_string(), "person 0: 3 keypoint numbers"),
        (r#"[{"keypoints": "many"}]"#.to_string(), "instance 0: keypoints is neither"),
        (r#"{"people": [{"pose_keypoints_2d": "x"}]}"#.to_string(), "invalid OpenPose JSON"),
        (format!("{{\"people\": [{{\"pose_keypoints_2d\": [{}]}}]}}", vec!["null"; 75].join(",")), "invalid OpenPose JSON"),
    ];
    for (body, expect) in cases {
        std::fs::write(&file, body).unwrap();
        let err = posefuse::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).err().expect("an error").to_string();
        assert!(err.contains("cam02_000000000001_keypoints.json") && err.contains(expect), "{err}");
    }
    // A missing frame is read as no person there, and the rest still reconstructs.
    std::fs::remove_file(&file).unwrap();
    let s = posefuse::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).unwrap();
    assert!(s.detections[1][1].is_empty());
    // A camera more than the calibration has.
    std::fs::create_dir_all(dir.join("cam09_json")).unwrap();
    std::fs::write(dir.join("cam09_json/cam09_000000000000_keypoints.json"), "[]").unwrap();
    let err = posefuse::datasets::keypoint_scene(&calib, &dir, 25.0, 4.0, 6.0).err().unwrap().to_string();
    assert!(err.contains("4 camera folders") && err.contains("3 cameras"), "{err}");
}
