//! `posefuse live` on recordings replayed into a folder as a detector would write them, frame
//! by frame by a writer thread at their frame rates: the real Pose2Sim demo's keypoints (4
//! cameras, one dropping five frames), Shelf 300-449 and CMU Panoptic 600-689 (5 HD cameras,
//! 5 people). Every frame is written once, in order, near or as good as the batch result; a
//! rerun resumes after the last frame written; a file written in pieces is waited for, frames
//! whose files were removed unread are said and skipped, and a folder that never appears ends
//! the run.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_posefuse");

/// The camera folders (`<camera>_json`) of a keypoint folder, sorted.
fn camera_folders(src: &Path) -> Vec<String> {
    let mut cams: Vec<String> = std::fs::read_dir(src).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with("_json")).collect();
    cams.sort();
    cams
}

/// `<camera>_<frame>_keypoints.json` of a camera folder `<camera>_json`.
fn keypoint_name(cam: &str, f: usize) -> String {
    format!("{}_{f:012}_keypoints.json", cam.trim_end_matches("_json"))
}

/// An empty scratch folder of this test process, `posefuse-live-<name>-<pid>`.
fn fresh(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("posefuse-live-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Copies frames `frames` of every camera of `src` (`<camera>_json/<camera>_<frame>_keypoints.json`)
/// into `dst`, `per_s` frames a second; camera `drop.0`'s files of frames in `drop.1` are never
/// written.
fn replay(src: &Path, dst: &Path, frames: std::ops::Range<usize>, per_s: f64, drop: (&'static str, std::ops::Range<usize>)) -> std::thread::JoinHandle<()> {
    let (src, dst) = (src.to_path_buf(), dst.to_path_buf());
    let cams = camera_folders(&src);
    for cam in &cams {
        std::fs::create_dir_all(dst.join(cam)).unwrap();
    }
    std::thread::spawn(move || {
        let start = std::time::Instant::now();
        for (k, f) in frames.enumerate() {
            for cam in &cams {
                if cam == drop.0 && drop.1.contains(&f) {
                    continue;
                }
                let name = keypoint_name(cam, f);
                std::fs::copy(src.join(cam).join(&name), dst.join(cam).join(&name)).unwrap();
            }
            // On a schedule, so that slow copies do not slow the frame rate down.
            let next = std::time::Duration::from_secs_f64((k + 1) as f64 / per_s);
            std::thread::sleep(next.saturating_sub(start.elapsed()));
        }
    })
}

/// `posefuse live` on `pose` at the demo's 60 fps and 16 hypotheses until frame `until`, with
/// `args` besides.
fn live_on(calib: &Path, pose: &Path, out: &Path, until: usize, args: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .args(["live", "--calib", calib.to_str().unwrap(), "--detections", pose.to_str().unwrap(), "--out-dir", out.to_str().unwrap()])
        .args(["--fps", "60", "--hypotheses", "16", "--until", &until.to_string()])
        .args(args)
        .output()
        .unwrap()
}

fn live(calib: &Path, pose: &Path, out: &Path, until: usize) -> (String, String) {
    let o = live_on(calib, pose, out, until, &["--camera-timeout", "0.5", "--idle", "30", "--json", "--csv"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

/// Per frame of `lines` (poses.jsonl), each person's mean joint distance to the nearest person
/// of `batch` at that frame.
fn distances(lines: &str, batch: &[posefuse::PoseFrame]) -> Vec<f64> {
    let mut d = Vec::new();
    for line in lines.lines() {
        let (frame, poses) = posefuse::output::poses_json::parse_frame_line(line).unwrap();
        for p in &poses {
            let near = batch.iter().filter(|q| q.frame == frame).map(|q| (0..14).map(|j| (0..3).map(|k| ((p.joints[j][k] - q.joints[j][k]) as f64).powi(2)).sum::<f64>().sqrt()).sum::<f64>() / 14.0).fold(f64::INFINITY, f64::min);
            d.push(near);
        }
    }
    d.sort_by(f64::total_cmp);
    d
}

#[test]
fn live_writes_every_frame_once_near_the_batch_result_and_resumes() {
    let Some(demo) = common::shared("datasets/pose2sim-demo") else { return };
    let dir = fresh("follow");
    let (pose, out) = (dir.join("pose"), dir.join("out"));
    let calib = demo.join("calibration/Calib_qualisys.toml");
    let writer = replay(&demo.join("pose"), &pose, 0..60, 30.0, ("cam04_json", 20..25));
    let (summary, log) = live(&calib, &pose, &out, 59);
    writer.join().unwrap();
    let s: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!((s["written_frames"].as_u64(), s["last_frame"].as_u64()), (Some(60), Some(59)));
    assert!(s["lag_s"]["median"].as_f64().unwrap() >= 0.0 && s["lag_s"]["p99"].as_f64().unwrap() >= s["lag_s"]["median"].as_f64().unwrap());
    assert_eq!(log.matches("cam04_json: no file for frame").count(), 1, "the missing camera is said once: {log}");
    let text = std::fs::read_to_string(out.join("poses.jsonl")).unwrap();
    let frames: Vec<usize> = text.lines().map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().0).collect();
    assert_eq!(frames, (0..60).collect::<Vec<_>>());

    // Near what reconstruct makes of the same 60 frames at once (the window differs: live sees
    // a few frames ahead, batch all of them).
    let o = Command::new(BIN).args(["--quiet", "reconstruct", "--calib", calib.to_str().unwrap(), "--detections", pose.to_str().unwrap(), "--fps", "60", "--hypotheses", "16", "--out-dir", dir.join("batch").to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let batch = posefuse::output::poses_json::read(&dir.join("batch/poses.json")).unwrap();
    let d = distances(&text, &batch);
    let (median, p95) = (d[d.len() / 2], d[d.len() * 95 / 100]);
    assert!(d.len() >= 60 && median < 0.01 && p95 < 0.03, "live vs batch: median {median} m, p95 {p95} m over {} poses", d.len());

    // Rerun on the same output: resumes after frame 59, writes the rest once.
    let writer = replay(&demo.join("pose"), &pose, 60..80, 60.0, ("", 0..0));
    let (summary, log) = live(&calib, &pose, &out, 79);
    writer.join().unwrap();
    assert!(log.contains("resuming after frame 59"), "{log}");
    let s: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(s["written_frames"].as_u64(), Some(20));
    let text = std::fs::read_to_string(out.join("poses.jsonl")).unwrap();
    let frames: Vec<usize> = text.lines().map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().0).collect();
    assert_eq!(frames, (0..80).collect::<Vec<_>>());
    // The CSV holds the same rows, once each, under one header.
    let csv = std::fs::read_to_string(out.join("poses.csv")).unwrap();
    assert_eq!(csv.matches("r_ankle_x").count(), 1);
    let rows: Vec<(usize, usize)> = csv.lines().skip(1).map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        (f[f.len() - 2].parse().unwrap(), f[f.len() - 3].parse().unwrap())
    }).collect();
    let lines: Vec<(usize, usize)> = text.lines().flat_map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().1.into_iter().map(|p| (p.frame, p.person))).collect();
    assert_eq!(rows, lines);
    let ids: std::collections::BTreeSet<usize> = text.lines().flat_map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().1.into_iter().map(|p| p.person)).collect();
    assert_eq!(ids.len(), 1, "one person, one identity across the restart: {ids:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The demo's camera folders, made empty under `dir/pose`: (its pose folder, `dir/pose`,
/// `dir/out`, the camera folders' names).
fn empty_copy(demo: &Path, dir: &Path) -> (PathBuf, PathBuf, PathBuf, Vec<String>) {
    let (src, pose) = (demo.join("pose"), dir.join("pose"));
    let cams = camera_folders(&src);
    for cam in &cams {
        std::fs::create_dir_all(pose.join(cam)).unwrap();
    }
    (src, pose, dir.join("out"), cams)
}

/// A file the detector writes in pieces, half of it there for a second (seen "whole" at that
/// size), is read again until it is finished instead of ending the run with its JSON error.
#[test]
fn a_file_written_in_pieces_is_read_once_finished() {
    let Some(demo) = common::shared("datasets/pose2sim-demo") else { return };
    let dir = fresh("pieces");
    let (src, pose, out, cams) = empty_copy(&demo, &dir);
    let writer = std::thread::spawn(move || {
        let late = (cams.last().unwrap().clone(), 5);
        let whole = std::fs::read(src.join(&late.0).join(keypoint_name(&late.0, late.1))).unwrap();
        let start = std::time::Instant::now();
        for f in 0..40 {
            for cam in &cams {
                let n = keypoint_name(cam, f);
                let bytes = std::fs::read(src.join(cam).join(&n)).unwrap();
                let cut = if (cam, f) == (&late.0, late.1) { bytes.len() / 2 } else { bytes.len() };
                std::fs::write(pose.join(cam).join(&n), &bytes[..cut]).unwrap();
            }
            if f == 35 {
                std::fs::write(pose.join(&late.0).join(keypoint_name(&late.0, late.1)), &whole).unwrap();
            }
            std::thread::sleep(std::time::Duration::from_secs_f64((f + 1) as f64 / 30.0).saturating_sub(start.elapsed()));
        }
    });
    let o = live_on(&demo.join("calibration/Calib_qualisys.toml"), &dir.join("pose"), &out, 39, &["--latency", "2", "--idle", "10", "--backend", "cpu"]);
    writer.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(out.join("poses.jsonl")).unwrap().lines().count(), 40);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A detector that keeps only its last 10 files (a ring buffer) behind 30 frames of latency:
/// the frames removed before they were read are said and left out, the run goes on and writes
/// the rest, up to the last frame.
#[test]
fn frames_whose_files_were_removed_are_said_and_skipped() {
    let Some(demo) = common::shared("datasets/pose2sim-demo") else { return };
    let dir = fresh("ring");
    let (src, pose, out, cams) = empty_copy(&demo, &dir);
    let writer = std::thread::spawn(move || {
        let start = std::time::Instant::now();
        for f in 0..60 {
            for cam in &cams {
                std::fs::copy(src.join(cam).join(keypoint_name(cam, f)), pose.join(cam).join(keypoint_name(cam, f))).unwrap();
                if f >= 10 {
                    std::fs::remove_file(pose.join(cam).join(keypoint_name(cam, f - 10))).unwrap();
                }
            }
            std::thread::sleep(std::time::Duration::from_secs_f64((f + 1) as f64 / 60.0).saturating_sub(start.elapsed()));
        }
    });
    let o = live_on(&demo.join("calibration/Calib_qualisys.toml"), &dir.join("pose"), &out, 59, &["--latency", "30", "--idle", "10", "--backend", "cpu"]);
    writer.join().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("their files were removed before they were written: left out"), "{err}");
    let frames: Vec<usize> = std::fs::read_to_string(out.join("poses.jsonl")).unwrap().lines().map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().0).collect();
    assert!(frames.len() < 60 && frames.last() == Some(&59) && frames.windows(2).all(|w| w[0] < w[1]), "{frames:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A --detections folder that never appears (a mistyped path) ends the run with an error
/// after --idle seconds, instead of waiting for ever.
#[test]
fn a_folder_that_never_appears_ends_after_idle() {
    let Some(demo) = common::shared("datasets/pose2sim-demo") else { return };
    let dir = fresh("never");
    let calib = demo.join("calibration/Calib_qualisys.toml");
    let child = Command::new(BIN)
        .args(["live", "--calib", calib.to_str().unwrap(), "--detections", dir.join("never").to_str().unwrap(), "--out-dir", dir.join("out").to_str().unwrap()])
        .args(["--fps", "60", "--idle", "1", "--backend", "cpu"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (status, err) = common::wait_at_most(child, 60, "live after --idle 1");
    assert!(!status.success());
    assert!(err.contains("no camera folder appeared in 1 s (--idle)") && err.contains("never"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Shelf 300-449's PAF-assembled people written as per-frame OpenPose BODY_25 JSON (limbs at
/// their keypoints, the neck at 1, the head centre at the nose, which the reader takes as the
/// head where ears and eyes are absent), so batch and live read the same 2D people.
fn write_shelf_json(scene: &posefuse::Scene, dir: &Path) {
    let limbs = posefuse::input::openpose_json::Layout::Body25.limb_sources();
    for (c, per_frame) in scene.detections.iter().enumerate() {
        for (f, people) in per_frame.iter().enumerate() {
            let cam = dir.join(format!("cam{c}_json"));
            std::fs::create_dir_all(&cam).unwrap();
            let people: Vec<serde_json::Value> = people.iter().map(|d| {
                let mut k = vec![0.0f32; 75];
                let mut put = |i: usize, j: [f32; 3]| k[3 * i..3 * i + 3].copy_from_slice(&j);
                for (j, &s) in limbs.iter().enumerate() {
                    put(s, d.joints[j]);
                }
                put(1, d.joints[posefuse::model::body::NECK]);
                put(0, d.joints[posefuse::model::body::HEAD_TOP]);
                serde_json::json!({"pose_keypoints_2d": k})
            }).collect();
            let name = format!("cam{c}_{:012}_keypoints.json", scene.first_frame + f);
            std::fs::write(cam.join(name), serde_json::json!({"people": people}).to_string()).unwrap();
        }
    }
}

#[test]
fn live_on_shelf_scores_within_a_point_of_batch() {
    let Some(shelf) = common::shared("datasets/shelf") else { return };
    let scene = posefuse::input::datasets::shelf(&shelf, None, None).unwrap().select_frames(300, 449).unwrap();
    let dir = fresh("shelf");
    let all = dir.join("all");
    write_shelf_json(&scene, &all);
    let calib = shelf.join("calibration_shelf.json");
    let gt = scene.gt.as_ref().unwrap();
    let o = Command::new(BIN).args(["--quiet", "reconstruct", "--calib", calib.to_str().unwrap(), "--detections", all.to_str().unwrap(), "--fps", "25", "--out-dir", dir.join("batch").to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let batch = posefuse::output::poses_json::read(&dir.join("batch/poses.json")).unwrap();
    let batch_pcp = posefuse::eval::evaluate(gt, &batch, Some((300, 449)), None).mean_endpoint_average;

    // The same files replayed at 25 fps into the folder live follows.
    let pose = dir.join("pose");
    let writer = replay(&all, &pose, 300..450, 25.0, ("", 0..0));
    let o = Command::new(BIN).args(["--quiet", "live", "--calib", calib.to_str().unwrap(), "--detections", pose.to_str().unwrap(), "--fps", "25", "--until", "449", "--idle", "60", "--out-dir", dir.join("live").to_str().unwrap()]).output().unwrap();
    writer.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(dir.join("live/poses.jsonl")).unwrap();
    let live: Vec<posefuse::PoseFrame> = text.lines().flat_map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap().1).collect();
    assert_eq!(text.lines().count(), 150);
    let live_pcp = posefuse::eval::evaluate(gt, &live, Some((300, 449)), None).mean_endpoint_average;
    eprintln!("Shelf 300-449 mean-endpoint PCP: batch {batch_pcp:.2}, live {live_pcp:.2}; {}", String::from_utf8_lossy(&o.stdout).trim());
    assert!((live_pcp - batch_pcp).abs() <= 1.0 && batch_pcp > 95.0, "batch {batch_pcp:.2}, live {live_pcp:.2}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// CMU Panoptic 600-689 replayed at its 29.97 fps (5 HD cameras, real OpenPose BODY_25, five
/// people at a table): every frame written once, in order, each frame holding the people that
/// `reconstruct` finds on the same files (within one), five identities as batch has; the lag
/// reported. This machine does not keep up with 5 people at 29.97 fps (measured on a 2-core
/// VM: lag 18 s at the default 64 hypotheses), so it runs at 16.
#[test]
fn live_on_panoptic_follows_five_people() {
    let Some(pizza) = common::shared("datasets/panoptic-pizza1") else { return };
    let dir = fresh("panoptic");
    let (pose, calib) = (dir.join("pose"), pizza.join("calibration/Calib.toml"));
    let writer = replay(&pizza.join("pose"), &pose, 600..690, 29.97, ("", 0..0));
    let o = Command::new(BIN)
        .args(["--quiet", "live", "--calib", calib.to_str().unwrap(), "--detections", pose.to_str().unwrap(), "--out-dir", dir.join("live").to_str().unwrap()])
        .args(["--fps", "29.97", "--hypotheses", "16", "--idle", "60", "--until", "689", "--json"])
        .output()
        .unwrap();
    writer.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((s["written_frames"].as_u64(), s["last_frame"].as_u64()), (Some(90), Some(689)));
    let text = std::fs::read_to_string(dir.join("live/poses.jsonl")).unwrap();
    let live: Vec<(usize, Vec<posefuse::PoseFrame>)> = text.lines().map(|l| posefuse::output::poses_json::parse_frame_line(l).unwrap()).collect();
    assert_eq!(live.iter().map(|f| f.0).collect::<Vec<_>>(), (600..690).collect::<Vec<_>>());
    let o = Command::new(BIN).args(["--quiet", "reconstruct", "--calib", calib.to_str().unwrap(), "--detections", pose.to_str().unwrap(), "--fps", "29.97", "--hypotheses", "16", "--out-dir", dir.join("batch").to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let batch = posefuse::output::poses_json::read(&dir.join("batch/poses.json")).unwrap();
    let ids = |poses: &mut dyn Iterator<Item = &posefuse::PoseFrame>| poses.map(|p| p.person).collect::<std::collections::BTreeSet<_>>().len();
    let off = live.iter().filter(|(f, poses)| poses.len().abs_diff(batch.iter().filter(|p| p.frame == *f).count()) > 1).count();
    eprintln!("Panoptic 600-689 live: {} identities (batch {}), {off} frames more than one person off batch; lag {}", ids(&mut live.iter().flat_map(|f| &f.1)), ids(&mut batch.iter()), s["lag_s"]);
    assert_eq!(off, 0);
    assert_eq!(ids(&mut live.iter().flat_map(|f| &f.1)), ids(&mut batch.iter()));
    assert!(s["lag_s"]["p99"].as_f64().unwrap() >= s["lag_s"]["median"].as_f64().unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--idle 0` on a folder whose files are all there reads them all and ends: every frame
/// written, none left unsaid.
#[test]
fn idle_zero_with_the_files_present_writes_every_frame() {
    let Some(demo) = common::shared("datasets/pose2sim-demo") else { return };
    let dir = fresh("idle-zero");
    let o = Command::new(BIN)
        .args(["live", "--calib", demo.join("calibration/Calib_qualisys.toml").to_str().unwrap(), "--detections", demo.join("pose").to_str().unwrap(), "--out-dir", dir.to_str().unwrap()])
        .args(["--fps", "60", "--hypotheses", "16", "--idle", "0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines = std::fs::read_to_string(dir.join("poses.jsonl")).unwrap();
    let cam = demo.join("pose").join(&camera_folders(&demo.join("pose"))[0]);
    let frames = std::fs::read_dir(cam).unwrap().filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".json")).count();
    assert!(frames >= 20 && lines.lines().count() == frames, "{frames} frames: {}", String::from_utf8_lossy(&o.stdout));
    std::fs::remove_dir_all(&dir).unwrap();
}
