//! The binary on careless and hostile input, one case per class: a generated keypoint
//! recording (a synthetic scene's detections as BODY_25 OpenPose JSON and its cameras as a
//! Calib.toml), each case a fresh copy with one thing wrong. Every case asserts the exit
//! code, that the message names the culprit, that no input file changed, and that the output
//! folder holds either all of the earlier run's files or all of the new run's.

mod common;

use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;


struct Case {
    name: &'static str,
    /// Changes the fresh recording at the given root.
    setup: fn(&Path),
    args: &'static [&'static str],
    /// Expected exit status, and what the message (the error, or a warning where the run
    /// goes on) must name.
    code: i32,
    culprit: &'static str,
}

const CASES: &[Case] = &[
    // Input limits before allocating.
    Case { name: "timestamp-named file", setup: |r| copy(r, "pose/cam0_json/cam0_000000000003_keypoints.json", "pose/cam0_json/cam0_20240101120000_keypoints.json"), args: &[], code: 1, culprit: "cam0_20240101120000_keypoints.json" },
    Case { name: "stray file outside the range", setup: |r| copy(r, "pose/cam0_json/cam0_000000000003_keypoints.json", "pose/cam0_json/cam0_000002000000_keypoints.json"), args: &["--frames-range", "0..5"], code: 0, culprit: "" },
    Case { name: "a range past the files", setup: |_| {}, args: &["--frames-range", "3..40"], code: 1, culprit: "frames 3..40 are outside the keypoint files, which hold frames 0..5" },
    Case { name: "a camera's pose inverted", setup: |r| inverted_pose(r), args: &[], code: 0, culprit: "lie in front of it and inside its image" },
    Case { name: "keypoints far outside the image", setup: |r| shrink_image(r), args: &[], code: 0, culprit: "far outside camera cam2" },
    Case { name: "a FIFO among the files", setup: |r| fifo(&r.join("pose/cam0_json/cam0_000000000009_keypoints.json")), args: &[], code: 0, culprit: "not regular files" },
    Case { name: "too many threads", setup: |_| {}, args: &["--threads", "100000"], code: 1, culprit: "--threads" },
    Case { name: "sigma far too small", setup: |_| {}, args: &["--temporal-sigma", "1e-20"], code: 1, culprit: "--temporal-sigma" },
    Case { name: "a billion-pixel image", setup: |r| huge_image(r), args: &[], code: 1, culprit: "image size" },
    // Outputs.
    Case { name: "--out is the calibration", setup: |_| {}, args: &["--out", "Calib.toml"], code: 1, culprit: "Calib.toml" },
    Case { name: "--out is a keypoint file", setup: |_| {}, args: &["--out", "pose/cam1_json/cam1_000000000001_keypoints.json"], code: 1, culprit: "cam1_000000000001_keypoints.json" },
    Case { name: "--out-dir is a file", setup: |r| std::fs::write(r.join("afile"), "x").unwrap(), args: &["--out-dir", "afile"], code: 1, culprit: "afile" },
    Case { name: "poses.csv is a folder", setup: |r| std::fs::create_dir_all(r.join("out/poses.csv")).unwrap(), args: &["--export", "json,csv"], code: 1, culprit: "poses.csv" },
    // Rigs.
    Case { name: "every camera the same", setup: |r| same_cameras(r), args: &[], code: 1, culprit: "stand at one place" },
    Case { name: "one camera in millimetres", setup: |r| millimetres(r), args: &[], code: 1, culprit: "other units" },
];

/// A named pipe, which a reader would wait on forever.
fn fifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().is_ok_and(|s| s.success());
    assert!(ok, "mkfifo {}", path.display());
}

fn copy(root: &Path, from: &str, to: &str) {
    std::fs::copy(root.join(from), root.join(to)).unwrap();
}

/// The recording's Calib.toml rewritten with its cameras changed by `edit`.
fn calibrate(root: &Path, edit: impl FnOnce(&mut Vec<posefuse::model::camera::Camera>)) {
    let mut cams = small_scene(6, 5).cameras;
    edit(&mut cams);
    std::fs::write(root.join("Calib.toml"), posefuse::input::calib_toml::to_string(&cams)).unwrap();
}

/// The last camera's pose written camera-to-world (R^T and its centre), the others
/// world-to-camera.
fn inverted_pose(root: &Path) {
    calibrate(root, |cams| {
        let last = cams.last_mut().unwrap();
        // The stored rows as columns: R^T, whose rows are R's columns.
        let rt = glam::DMat3::from_cols_array_2d(&last.rotation);
        let centre = last.centre();
        last.rotation = [rt.row(0).to_array(), rt.row(1).to_array(), rt.row(2).to_array()];
        last.translation = centre.to_array();
    });
}

/// The last camera's image a tenth of its size: its keypoints fall far outside it.
fn shrink_image(root: &Path) {
    calibrate(root, |cams| {
        let last = cams.last_mut().unwrap();
        (last.width, last.height, last.cx, last.cy) = (last.width / 10, last.height / 10, last.cx / 10.0, last.cy / 10.0);
    });
}

/// The first camera's image a billion pixels wide.
fn huge_image(root: &Path) {
    calibrate(root, |cams| cams[0].width = 1_000_000_000);
}

/// Every camera the first one, under its own name.
fn same_cameras(root: &Path) {
    calibrate(root, |cams| {
        let first = cams[0].clone();
        cams.iter_mut().for_each(|c| *c = posefuse::model::camera::Camera { name: c.name.clone(), ..first.clone() });
    });
}

/// The last camera's translation in millimetres, the others in metres.
fn millimetres(root: &Path) {
    calibrate(root, |cams| {
        let last = cams.last_mut().unwrap();
        last.translation = last.translation.map(|t| t * 1000.0);
    });
}

fn posefuse(root: &Path, args: &[&str]) -> std::process::Output {
    let mut all = vec!["reconstruct", "--calib", "Calib.toml", "--detections", "pose", "--hypotheses", "16", "--backend", "cpu", "--fps", "25"];
    if !args.contains(&"--out-dir") {
        all.extend(["--out-dir", "out"]);
    }
    all.extend_from_slice(args);
    Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&all).current_dir(root).env("NODEVICE_SELECT", "1").env("RUST_BACKTRACE", "1").output().unwrap()
}

#[test]
fn each_class_of_bad_input_is_one_clear_line_and_changes_no_file() {
    let base = std::env::temp_dir().join(format!("posefuse-hostile-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let mut failures = Vec::new();
    for (k, case) in CASES.iter().enumerate() {
        let root = base.join(format!("case{k}"));
        recording(&root);
        // An earlier good run's output, with a user's own file beside it.
        let o = posefuse(&root, &["--export", "json,trc"]);
        assert!(o.status.success(), "{}: the earlier run failed: {}", case.name, String::from_utf8_lossy(&o.stderr));
        std::fs::write(root.join("out/poses.tmp-posefuse"), "the user's").unwrap();
        (case.setup)(&root);
        let before = snapshot(&root);
        let o = posefuse(&root, case.args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        let after = snapshot(&root);
        let code = o.status.code().unwrap_or(-1);
        let outside_changed: Vec<&PathBuf> = before.keys().filter(|p| !p.starts_with(root.join("out")) && after.get(*p) != before.get(*p)).collect();
        let out_now: BTreeMap<&PathBuf, &Vec<u8>> = after.iter().filter(|(p, _)| p.starts_with(root.join("out"))).collect();
        let out_then: BTreeMap<&PathBuf, &Vec<u8>> = before.iter().filter(|(p, _)| p.starts_with(root.join("out"))).collect();
        let mut wrong = Vec::new();
        if code != case.code {
            wrong.push(format!("exit {code}, expected {}", case.code));
        }
        if case.code != 0 && !(err.starts_with("posefuse: error:") && err.contains(case.culprit) && err.lines().count() == 1) {
            wrong.push(format!("message {err:?} is not one line naming {:?}", case.culprit));
        }
        if case.code == 0 && !err.contains(case.culprit) {
            wrong.push(format!("no warning naming {:?} in {err:?}", case.culprit));
        }
        if !outside_changed.is_empty() {
            wrong.push(format!("inputs changed: {outside_changed:?}"));
        }
        if case.code != 0 && out_now != out_then {
            wrong.push("a failed run changed the output folder".into());
        }
        if after.get(&root.join("out/poses.tmp-posefuse")).map(|b| &b[..]) != Some(b"the user's") {
            wrong.push("the user's file in the output folder changed".into());
        }
        if !wrong.is_empty() {
            failures.push(format!("{}: {}", case.name, wrong.join("; ")));
        }
    }
    std::fs::remove_dir_all(&base).unwrap();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A new run with fewer outputs removes what the earlier one wrote and this one does not, and
/// nothing else; camera folders whose names match no calibration camera are matched by
/// position with a warning that says so.
#[test]
fn a_rerun_replaces_its_own_files_and_names_a_positional_match() {
    let root = std::env::temp_dir().join(format!("posefuse-hostile-rerun-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    recording(&root);
    assert!(posefuse(&root, &["--export", "json,csv,trc"]).status.success());
    let trc: Vec<PathBuf> = snapshot(&root.join("out")).into_keys().filter(|p| p.extension().is_some_and(|e| e == "trc")).collect();
    assert!(trc.len() >= 2, "{trc:?}");
    std::fs::write(root.join("out/person_77.trc"), "the user's").unwrap();
    let o = posefuse(&root, &["--export", "json"]);
    assert!(o.status.success());
    let left: Vec<String> = snapshot(&root.join("out")).into_keys().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(left, [".posefuse-lock", ".posefuse-written", "person_77.trc", "poses.json"]);

    for (c, name) in ["front", "back", "left"].iter().enumerate() {
        std::fs::rename(root.join(format!("pose/cam{c}_json")), root.join(format!("pose/{name}_json"))).unwrap();
    }
    let o = posefuse(&root, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("by position") && err.contains("front_json"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Numeric options at NaN, infinity, below or far above their range: an error naming the
/// option, never a panic, a hang or a run that fills the machine (each is given 60 s).
#[test]
fn out_of_range_numbers_are_errors_naming_the_option() {
    let root = std::env::temp_dir().join(format!("posefuse-hostile-numbers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    recording(&root);
    let cases: &[(&str, &str, &str)] = &[
        ("live", "--camera-timeout", "nan"),
        ("live", "--camera-timeout", "-1"),
        ("live", "--camera-timeout", "1e300"),
        ("live", "--idle", "nan"),
        ("live", "--idle", "inf"),
        ("live", "--fps", "nan"),
        ("reconstruct", "--fps", "inf"),
        ("reconstruct", "--map-scale", "inf"),
        ("reconstruct", "--peak-sigma", "nan"),
        ("reconstruct", "--temporal-sigma", "nan"),
        ("reconstruct", "--damping", "nan"),
        ("reconstruct", "--iou", "inf"),
        ("reconstruct", "--limb-cap", "inf"),
        ("reconstruct", "--min-confidence", "nan"),
        ("reconstruct", "--link-gap", "1e300"),
        ("built-in", "--frames", "10000000"),
        ("built-in", "--away", "nan"),
    ];
    for &(how, flag, value) in cases {
        let mut args: Vec<&str> = match how {
            "live" => vec!["live", "--calib", "Calib.toml", "--detections", "pose", "--idle", "1", "--out-dir", "live-out"],
            "reconstruct" => vec!["reconstruct", "--calib", "Calib.toml", "--detections", "pose", "--out-dir", "out"],
            _ => vec!["reconstruct", "--out-dir", "out"],
        };
        let given = format!("{flag}={value}");
        args.push(&given);
        let child = Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&args).current_dir(&root).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        let (status, err) = wait_at_most(child, 60, &format!("{how} {flag} {value}"));
        assert!(!status.success() && status.code() != Some(101) && !err.contains("panicked"), "{how} {flag} {value}: {status:?} {err}");
        assert!(err.contains(flag), "{how} {flag} {value}: the message does not name the option: {err}");
        assert!(!root.join("out").exists() && !root.join("live-out").exists(), "{how} {flag} {value}: an output folder was made");
    }
    std::fs::remove_dir_all(&root).unwrap();
}

/// Every option that takes a value, of `reconstruct` and of `live` (as their --help lists
/// them), at NaN, infinity, -1, 1e300 and ten million: the run ends within 60 s with exit 0, 1
/// or 2 (clap's usage errors), never a panic, and a failure is one `posefuse: error:` line.
#[test]
fn every_option_at_extreme_values_ends_cleanly() {
    let root = std::env::temp_dir().join(format!("posefuse-hostile-every-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    recording(&root);
    let options = |command: &str| -> Vec<String> {
        let help = Command::new(env!("CARGO_BIN_EXE_posefuse")).args([command, "--help"]).output().unwrap();
        let text = String::from_utf8_lossy(&help.stdout).into_owned();
        text.lines()
            .filter_map(|l| {
                let l = l.trim_start();
                let l = l.strip_prefix("-q, ").or_else(|| l.get(4..).filter(|_| l.as_bytes().get(2) == Some(&b',') && l.starts_with('-'))).unwrap_or(l);
                let (name, rest) = l.split_once(' ')?;
                (name.starts_with("--") && rest.starts_with('<')).then(|| name.to_string())
            })
            .collect()
    };
    let (reconstruct, live) = (options("reconstruct"), options("live"));
    assert!(reconstruct.len() > 40 && live.len() > 25 && reconstruct.iter().any(|o| o == "--limb-rounds"), "{reconstruct:?} {live:?}");
    let mut cases = Vec::new();
    for value in ["nan", "inf", "-1", "1e300", "10000000"] {
        for o in &reconstruct {
            // The built-in scene, small; an option of the base given again replaces it.
            let mut args = vec!["reconstruct".to_string(), "--backend".into(), "cpu".into(), "--out-dir".into(), "r-out".into()];
            for (k, v) in [("--frames", "4"), ("--people", "1"), ("--hypotheses", "8")] {
                if k != o {
                    args.extend([k.to_string(), v.to_string()]);
                }
            }
            args.push(format!("{o}={value}"));
            cases.push(args);
        }
        for o in &live {
            let mut args: Vec<String> = ["live", "--backend", "cpu", "--out-dir", "l-out", "--idle", "0", "--until", "5"].map(String::from).to_vec();
            let (calib, pose) = (root.join("Calib.toml").display().to_string(), root.join("pose").display().to_string());
            for (k, v) in [("--calib", calib.as_str()), ("--detections", pose.as_str()), ("--fps", "25"), ("--hypotheses", "8")] {
                if k != o {
                    args.extend([k.to_string(), v.to_string()]);
                }
            }
            args.push(format!("{o}={value}"));
            cases.push(args);
        }
    }
    let failures: Vec<String> = std::thread::scope(|s| {
        let chunks: Vec<&[Vec<String>]> = cases.chunks(cases.len().div_ceil(2)).collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .enumerate()
            .map(|(t, chunk)| {
                let dir = root.join(format!("t{t}"));
                std::fs::create_dir_all(&dir).unwrap();
                s.spawn(move || {
                    let mut bad = Vec::new();
                    for args in chunk {
                        let child = Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args).current_dir(&dir).env("NODEVICE_SELECT", "1").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
                        let (status, err) = wait_at_most(child, 60, &args.join(" "));
                        let error_lines = err.lines().filter(|l| l.starts_with("posefuse: error:")).count();
                        let clean = matches!(status.code(), Some(0..=2)) && !err.contains("panicked") && (status.success() || (error_lines == 1 && err.lines().last().is_some_and(|l| l.starts_with("posefuse: error:"))));
                        if !clean {
                            bad.push(format!("{}: {status:?} {err:?}", args.join(" ")));
                        }
                    }
                    bad
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    std::fs::remove_dir_all(&root).unwrap();
    assert!(failures.is_empty(), "{} of {} runs did not end cleanly:\n{}", failures.len(), cases.len(), failures.join("\n"));
}
