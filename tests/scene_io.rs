//! The scene folder: written by `synth`, read back with the same reconstruction; bad input gets
//! a clear error that names the file and what is wrong.

mod common;

use common::*;
use posefuse::crf::Factors;
use posefuse::input::scene_dir;
use posefuse::output::poses_json;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn a_written_scene_reads_back_to_the_same_reconstruction() {
    let scene = small_scene(12, 8);
    let dir = tmp("roundtrip");
    scene_dir::write(&dir, &scene).unwrap();
    let back = scene_dir::read(&dir).unwrap();
    assert_eq!(back.maps().unwrap().data, scene.maps().unwrap().data);
    assert_eq!(back.detections, scene.detections);
    assert_eq!(back.cameras, scene.cameras);
    let cfg = config(Factors::All, 32);
    let (a, b) = (run_cpu(&scene, &cfg), run_cpu(&back, &cfg));
    assert_eq!(poses_json::to_string(&a.poses, &cfg), poses_json::to_string(&b.poses, &cfg));
    // poses.json reads back to the same poses (confidence rounded to 3 decimals).
    let p = dir.join("poses.json");
    poses_json::write(&p, &a.poses, &cfg).unwrap();
    let read = poses_json::read(&p).unwrap();
    assert_eq!(read.len(), a.poses.len());
    for (x, y) in read.iter().zip(&a.poses) {
        assert_eq!((x.person, x.frame), (y.person, y.frame));
        for j in 0..14 {
            assert_eq!(&x.joints[j][..3], &y.joints[j][..3]);
            assert!((x.joints[j][3] - y.joints[j][3]).abs() <= 5e-4);
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn expect_error(dir: &std::path::Path, needles: &[&str]) {
    let err = scene_dir::read(dir).err().expect("reading should fail").to_string();
    for n in needles {
        assert!(err.contains(n), "error {err:?} should mention {n:?}");
    }
}

#[test]
fn bad_scenes_give_clear_errors() {
    let scene = small_scene(4, 9);

    // Detections for fewer cameras than the calibration has.
    let dir = tmp("cams");
    scene_dir::write(&dir, &scene).unwrap();
    let p = dir.join("detections.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["cameras"].as_array_mut().unwrap().pop();
    std::fs::write(&p, v.to_string()).unwrap();
    expect_error(&dir, &["detections.json", "2 cameras", "3 cameras"]);

    // A NaN in a heat map.
    let dir = tmp("nan");
    let mut bad = scene.clone();
    let o = bad.maps().unwrap().offset(2, 1, 5) + 17;
    bad.maps_mut().unwrap().data[o] = f32::NAN;
    scene_dir::write(&dir, &bad).unwrap();
    expect_error(&dir, &["frame 2", "camera 1", "joint 5", "NaN"]);

    // A truncated heat-map file.
    let dir = tmp("trunc");
    scene_dir::write(&dir, &scene).unwrap();
    let h = dir.join("heatmaps").join("cam0.npy");
    let bytes = std::fs::read(&h).unwrap();
    std::fs::write(&h, &bytes[..bytes.len() / 2]).unwrap();
    expect_error(&dir, &["cam0.npy"]);

    // Not JSON at all.
    let dir = tmp("json");
    scene_dir::write(&dir, &scene).unwrap();
    std::fs::write(dir.join("scene.json"), "{\"format\": ").unwrap();
    expect_error(&dir, &["scene.json", "invalid JSON"]);
    for d in ["cams", "nan", "trunc", "json"] {
        let _ = std::fs::remove_dir_all(tmp(d));
    }
}

#[test]
fn an_empty_scene_and_a_frame_range_outside_the_data_are_errors() {
    let mut scene = small_scene(6, 10);
    let err = scene.select_frames(3, 9).err().unwrap().to_string();
    assert!(err.contains("outside the data") && err.contains("0..5"), "{err}");
    for per_cam in &mut scene.detections {
        per_cam.iter_mut().for_each(|f| f.clear());
    }
    let err = posefuse::reconstruct(&scene, &config(Factors::All, 32), &mut posefuse::bp::cpu::CpuEngine::new()).err().unwrap();
    assert!(matches!(err, posefuse::Error::EmptyScene(_)), "{err}");
    assert!(err.to_string().contains("two or more cameras"));
}
