//! Every text reader on corrupted variants of real and generated files: truncated, a byte
//! changed, a line dropped or doubled, a number replaced by NaN, infinity, a string or a
//! negative. The reader returns the data or an error naming the file; it never panics, and
//! a calibration it accepts is a valid one. Deterministic (seeded), so a failure reproduces.

mod common;

use common::*;
use posefuse::crf::Factors;
use posefuse::rng::hash;
use std::path::{Path, PathBuf};

const VARIANTS: u64 = 150;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-corrupt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Variant `k` of `text`.
fn corrupt(text: &str, k: u64) -> String {
    let b = text.as_bytes();
    let at = |salt: u64| (hash(k, &[salt]) % b.len().max(1) as u64) as usize;
    let lines: Vec<&str> = text.lines().collect();
    let line = (hash(k, &[9]) % lines.len().max(1) as u64) as usize;
    match k % 6 {
        0 => String::from_utf8_lossy(&b[..at(1)]).into_owned(),
        1 => {
            let mut v = b.to_vec();
            if !v.is_empty() {
                let i = at(2);
                v[i] = b"{}[]\":,.-0e9 x\n"[(hash(k, &[3]) % 15) as usize];
            }
            String::from_utf8_lossy(&v).into_owned()
        }
        2 => lines.iter().enumerate().filter(|(i, _)| *i != line).map(|(_, l)| *l).collect::<Vec<_>>().join("\n"),
        3 => lines.iter().enumerate().flat_map(|(i, l)| if i == line { vec![*l, *l] } else { vec![*l] }).collect::<Vec<_>>().join("\n"),
        _ => {
            // Replace the n-th number with something that is not a good number.
            let starts: Vec<usize> = (0..b.len()).filter(|&i| b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.'))).collect();
            if starts.is_empty() {
                return text.to_string();
            }
            let s = starts[(hash(k, &[4]) % starts.len() as u64) as usize];
            let e = (s..b.len()).find(|&i| !(b[i].is_ascii_digit() || b".eE+-".contains(&b[i]))).unwrap_or(b.len());
            let with = ["NaN", "1e999", "\"x\"", "-7", "0", "nan", ".inf"][(hash(k, &[5]) % 7) as usize];
            format!("{}{with}{}", &text[..s], &text[e..])
        }
    }
}

/// Runs `read` on every variant of `good` written to `path`; returns how many were accepted.
fn survive<T>(path: &Path, good: &str, read: impl Fn(&Path) -> posefuse::Result<T>, accepted_ok: impl Fn(&T)) -> usize {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let mut accepted = 0;
    for k in 0..VARIANTS {
        let text = corrupt(good, k);
        std::fs::write(path, &text).unwrap();
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| read(path))) {
            Err(_) => panic!("{name}, variant {k}: the reader panicked on:\n{}", &text[..text.len().min(2000)]),
            Ok(Ok(v)) => {
                accepted_ok(&v);
                accepted += 1;
            }
            Ok(Err(e)) => {
                let msg = e.to_string();
                assert!(msg.contains(&name) || msg.contains(&path.parent().unwrap().display().to_string()), "{name}, variant {k}: the error does not say where: {msg}");
            }
        }
    }
    std::fs::write(path, good).unwrap();
    eprintln!("{name}: {accepted} of {VARIANTS} variants accepted, the rest refused with an error");
    accepted
}

fn valid_cameras(cams: &Vec<posefuse::model::camera::Camera>) {
    assert!(!cams.is_empty());
    for c in cams {
        assert!(c.problem().is_none(), "accepted a bad camera: {:?}", c.problem());
    }
}

#[test]
fn calibration_readers_survive_corruption() {
    let scene = small_scene(2, 7);
    let dir = tmp("calib");
    let mut files: Vec<(PathBuf, String)> = vec![(dir.join("Calib.toml"), posefuse::input::calib_toml::to_string(&scene.cameras))];
    let (intri, extri) = posefuse::input::opencv_yml::to_strings(&scene.cameras);
    std::fs::write(dir.join("extri.yml"), &extri).unwrap();
    files.push((dir.join("intri.yml"), intri));
    for (set, f) in [("datasets/pose2sim-demo", "calibration/Calib.qca.txt"), ("datasets/pose2sim-demo", "calibration/Calib_qualisys.toml"), ("datasets/shelf", "calibration_shelf.json")] {
        if let Some(d) = shared(set) {
            let name = Path::new(f).file_name().unwrap();
            files.push((dir.join(name), std::fs::read_to_string(d.join(f)).unwrap()));
        }
    }
    for (path, good) in &files {
        let read = |p: &Path| posefuse::input::calibration::read(p, Some((1032, 776)));
        assert!(read(path).is_ok() || { std::fs::write(path, good).unwrap(); read(path).is_ok() }, "{} must read as written", path.display());
        let accepted = survive(path, good, read, valid_cameras);
        assert!(accepted < VARIANTS as usize, "{}: every variant accepted", path.display());
    }
}

#[test]
fn keypoint_and_pose_readers_survive_corruption() {
    let scene = small_scene(3, 2);
    let dir = tmp("keypoints");
    for c in 0..scene.cameras.len() {
        std::fs::create_dir_all(dir.join(format!("det/cam{c}_json"))).unwrap();
    }
    let frame_file = |c: usize, f: usize| dir.join(format!("det/cam{c}_json/f_{f}_keypoints.json"));
    let openpose = |c: usize, f: usize| {
        let people: Vec<serde_json::Value> = scene.detections[c][f]
            .iter()
            .map(|d| {
                let mut kp = vec![0.0f32; 75];
                for (j, &s) in [11, 10, 9, 12, 13, 14, 4, 3, 2, 5, 6, 7].iter().enumerate() {
                    kp[3 * s..3 * s + 3].copy_from_slice(&d.joints[j]);
                }
                serde_json::json!({"pose_keypoints_2d": kp})
            })
            .collect();
        serde_json::json!({"version": 1.3, "people": people}).to_string()
    };
    for c in 0..scene.cameras.len() {
        for f in 0..scene.frames {
            std::fs::write(frame_file(c, f), openpose(c, f)).unwrap();
        }
    }
    let det = dir.join("det");
    survive(&frame_file(1, 1), &openpose(1, 1), |_| posefuse::input::openpose_json::read_folder(&det, None), |k| assert_eq!(k.people.len(), scene.cameras.len()));
    let mmpose = r#"[{"keypoints": [[1.5, 2.5], [3.0, 4.0], [5, 6], [7, 8], [9, 10], [11, 12], [13, 14], [15, 16], [17, 18], [19, 20], [21, 22], [23, 24], [25, 26], [27, 28], [29, 30], [31, 32], [33, 34]], "keypoint_scores": [0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.9, 0.8, 0.7], "bbox": [[0, 0, 40, 40]]}]"#;
    let mm = tmp("mmpose");
    std::fs::create_dir_all(mm.join("a_json")).unwrap();
    // What an accepted variant reads as: one camera, one frame, keypoints that are numbers with
    // scores in [0, 1].
    let n = survive(&mm.join("a_json/x_0.json"), mmpose, |_| posefuse::input::openpose_json::read_folder(&mm, None), |k| {
        assert_eq!((k.people.len(), k.people[0].len()), (1, 1));
        for kp in k.people[0][0].iter().flatten() {
            assert!(kp.iter().all(|v| v.is_finite()) && (0.0..=1.0).contains(&kp[2]), "keypoint {kp:?}");
        }
    });
    assert!(n > 0, "no MMPose variant read, so none was checked");

    let cfg = config(Factors::Data, 16);
    let poses = run_cpu(&scene, &cfg).poses;
    let good = posefuse::output::poses_json::to_string(&poses, &cfg);
    survive(&dir.join("poses.json"), &good, posefuse::output::poses_json::read, |p| assert!(p.iter().all(|f| f.joints.iter().flatten().all(|v| v.is_finite() || v.is_nan()))));
}

#[test]
fn scene_folder_survives_corruption() {
    let scene = small_scene(2, 9);
    let cfg = config(Factors::All, 16);
    let dir = tmp("scene");
    posefuse::input::scene_dir::write(&dir, &scene).unwrap();
    for f in ["scene.json", "detections.json", "gt.json"] {
        let good = std::fs::read_to_string(dir.join(f)).unwrap();
        // An accepted variant is a scene of the shape written, which the pipeline runs: to poses
        // or to an error, never a panic or a non-finite joint.
        let n = survive(&dir.join(f), &good, |_| posefuse::input::scene_dir::read(&dir), |s| {
            assert_eq!((s.cameras.len(), s.frames, s.detections.len()), (scene.cameras.len(), scene.frames, scene.cameras.len()));
            if let Ok(r) = posefuse::reconstruct(s, &cfg, &mut posefuse::bp::cpu::CpuEngine::new()) {
                assert!(r.poses.iter().all(|p| p.joints.iter().flatten().all(|v| v.is_finite())), "{f}: a non-finite joint");
            }
        });
        assert!(n > 0, "{f}: no variant read, so no accepted scene was checked");
    }
}
