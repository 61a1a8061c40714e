//! The binary as a user runs it.

use std::process::Command;

fn posefuse(args: &[&str], envs: &[(&str, &str)]) -> std::process::Output {
    // Each run in a folder of its own: runs at once into one default --out-dir would be
    // refused (one writer per folder).
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let cwd = tmp(&format!("cwd-{}", RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
    std::fs::create_dir_all(&cwd).unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_posefuse"));
    c.args(args).current_dir(&cwd).env("NODEVICE_SELECT", "1");
    for (k, v) in envs {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SMALL: &[&str] = &["--people", "2", "--cameras", "3", "--frames", "8", "--hypotheses", "16", "--backend", "cpu"];

#[test]
fn reconstruct_json_summary_has_the_documented_fields() {
    let out = tmp("json").join("poses.json");
    let mut args = vec!["reconstruct", "--json", "--out", out.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    let o = posefuse(&args, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["frames", "people", "cameras", "backend", "mpjpe_m", "timings_s"] {
        assert!(!v[key].is_null(), "missing {key}: {v}");
    }
    assert_eq!(v["frames"], 8);
    assert!(v["pcp"]["mean_endpoint"].as_f64().unwrap() > 80.0);
    assert!(v["pcp"]["strict"].as_f64().is_some());
    assert!(v["timings_s"]["bp"].as_f64().is_some());
    // Identities: each with its frames; per ground-truth actor, the identities it was given.
    let ids = v["identities"].as_array().unwrap();
    assert_eq!(ids.len() as u64, v["people"].as_u64().unwrap());
    assert!(ids.iter().all(|i| i["frames"].as_u64().unwrap() >= 1 && i["first_frame"].as_u64() <= i["last_frame"].as_u64()));
    let actors = v["identity"]["actors"].as_array().unwrap();
    assert_eq!(actors.len(), 2);
    assert!(actors.iter().all(|a| a["switches"].as_u64().is_some() && !a["identities"].as_array().unwrap().is_empty()));
    assert!(v["tracking"]["ghosts"].is_array());
    // The measures that need no ground truth are there beside it: every person's bones, none
    // leaving its usual range on the synthetic people, and the reprojection error of keypoints
    // drawn with a few pixels of noise.
    let motion = v["motion"].as_array().unwrap();
    assert_eq!(motion.len(), ids.len());
    for m in motion {
        let bones = m["bones"].as_array().unwrap();
        assert_eq!(bones.len(), 8);
        assert!(bones.iter().all(|b| b["outside_frames"].as_array().unwrap().is_empty() && b["max_over_median"].as_f64().unwrap() < 1.5), "{m}");
    }
    let reprojection = v["reprojection"]["median_px"].as_f64().unwrap();
    assert!(reprojection > 0.0 && reprojection < 6.0, "reprojection median {reprojection} px");
    let poses = std::fs::read_to_string(&out).unwrap();
    assert!(poses.contains("\"format\": \"posefuse.poses/1\"") && !poses.contains("backend") && !poses.contains("timings"));
}

#[test]
fn synth_then_reconstruct_scene_equals_the_in_memory_scene() {
    let dir = tmp("synth");
    let o = posefuse(&["synth", "--out", dir.to_str().unwrap(), "--people", "2", "--cameras", "3", "--frames", "8"], &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    let mut args = vec!["reconstruct", "--out", a.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    assert!(posefuse(&args, &[]).status.success());
    let o = posefuse(&["reconstruct", "--scene", dir.to_str().unwrap(), "--hypotheses", "16", "--backend", "cpu", "--out", b.to_str().unwrap()], &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // A result may go beside the scene's files, never over one.
    let scene_json = dir.join("scene.json");
    let before = std::fs::read(&scene_json).unwrap();
    let o = posefuse(&["reconstruct", "--scene", dir.to_str().unwrap(), "--backend", "cpu", "--out", scene_json.to_str().unwrap()], &[]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("is the input"));
    assert_eq!(std::fs::read(&scene_json).unwrap(), before);
}

#[test]
fn gpu_without_an_adapter_fails_clearly_and_auto_falls_back() {
    let out = tmp("noadapter").join("p.json");
    let env = [("WGPU_ADAPTER_NAME", "no-such-adapter-anywhere")];
    let mut args = vec!["reconstruct", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&SMALL[..8]);
    let mut gpu = args.clone();
    gpu.extend(["--backend", "gpu"]);
    let o = posefuse(&gpu, &env);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no GPU adapter") && err.contains("mesa-vulkan-drivers") && err.contains("--backend cpu"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let mut auto = args.clone();
    auto.extend(["--backend", "auto"]);
    let o = posefuse(&auto, &env);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("using the CPU engine"));
    assert!(String::from_utf8_lossy(&o.stdout).contains("backend cpu"));
}

#[test]
fn auto_prefers_the_cpu_engine_over_a_software_adapter() {
    let out = tmp("auto").join("p.json");
    let mut args = vec!["reconstruct", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&SMALL[..8]);
    let o = posefuse(&args, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The adapter `reconstruct` would pick, as `posefuse info` marks it: "* [i] name (backend,
    // device type) ...", the device type Cpu for a software one (lavapipe in CI).
    let info = posefuse(&["info"], &[]);
    let info = String::from_utf8_lossy(&info.stdout);
    match info.lines().find(|l| l.starts_with("* ")) {
        Some(l) if !l.contains(", Cpu)") => assert!(stdout.contains("backend gpu"), "a hardware adapter ({l}) was not used:\n{stdout}\n{stderr}"),
        picked => {
            assert!(stdout.contains("backend cpu"), "{picked:?}: {stdout}");
            let reason = stderr.lines().find(|l| l.contains("using the CPU engine")).unwrap_or_else(|| panic!("no reason given: {stderr}"));
            let why = if picked.is_some() { "software" } else { "no GPU adapter" };
            assert!(reason.contains(why), "{picked:?}: {reason}");
        }
    }
}

/// `bench`'s default times the GPU engine only where `reconstruct` would use it: on a
/// hardware adapter; otherwise its JSON says why not, and `--backend gpu` times any adapter.
#[test]
fn bench_times_a_software_adapter_only_when_asked() {
    let small = ["--frames", "4", "--people", "2", "--cameras", "3", "--hypotheses", "16", "--repeat", "1", "--json"];
    let o = posefuse(&[&["bench"][..], &small].concat(), &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["cpu"]["bp_s"].as_f64().unwrap() > 0.0, "{v}");
    let gpu = &v["gpu"];
    match gpu["backend"].as_str() {
        Some(name) => assert!(!name.contains("llvmpipe") && gpu["bp_s"].as_f64().is_some(), "{v}"),
        None => assert!(gpu["bp_s"].is_null() && gpu["reason"].as_str().is_some_and(|r| r.contains("software") || r.contains("no GPU adapter")), "{v}"),
    }
    if gpu["reason"].as_str().is_some_and(|r| r.contains("software")) {
        let o = posefuse(&[&["bench", "--backend", "gpu"][..], &small].concat(), &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(v["gpu"]["bp_s"].as_f64().unwrap() > 0.0 && v["cpu"].is_null(), "{v}");
    }
}

/// An error is one line naming what is wrong, with RUST_BACKTRACE=1 in the environment too;
/// POSEFUSE_BACKTRACE=1 adds the backtrace.
#[test]
fn bad_options_are_one_line_errors_not_panics() {
    let cases: [(&[&str], &str); 6] = [
        (&["reconstruct", "--hypotheses", "20"], "--hypotheses"),
        (&["reconstruct", "--scene", "/nonexistent/dir", "--frames", "10"], "--frames is an option of the built-in scene"),
        (&["reconstruct", "--frames-range", "50..70", "--frames", "10"], "50..70"),
        (&["reconstruct", "--scene", "/nonexistent/dir"], "/nonexistent/dir"),
        (&["reconstruct", "--frames", "60", "--away", "3"], "--away"),
        (&["reconstruct", "--link-gap=-1"], "--link-gap"),
    ];
    for (bad, culprit) in cases {
        let o = posefuse(bad, &[("RUST_BACKTRACE", "1")]);
        assert!(!o.status.success(), "{bad:?} should fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.starts_with("posefuse: error:") && err.contains(culprit), "{bad:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{bad:?}: {err}");
    }
    // A keypoint recording's option given without one is refused, not ignored.
    for opt in ["--fps", "--map-scale", "--peak-sigma"] {
        let o = posefuse(&["reconstruct", "--frames", "8", opt, "30"], &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("--calib"), "{opt}: {err}");
    }
    // A WGPU_BACKEND that names no backend is named, not taken as "no adapter".
    let o = posefuse(&["reconstruct", "--frames", "8", "--backend", "gpu"], &[("WGPU_BACKEND", "bogus")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("WGPU_BACKEND=\"bogus\""), "{err}");
    let o = posefuse(cases[3].0, &[("POSEFUSE_BACKTRACE", "1")]);
    assert!(String::from_utf8_lossy(&o.stderr).lines().count() > 1);
}

/// `posefuse verify` on inputs sized for lavapipe: the built-in scene, a few frames of Shelf.
/// It needs an adapter: with POSEFUSE_REQUIRE_GPU=1 (CI) it must find one.
#[test]
fn verify_passes_on_the_built_in_scene_and_on_shelf_for_every_schedule() {
    let require = std::env::var("POSEFUSE_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let mut scenes: Vec<Vec<String>> = vec![["--frames", "10", "--people", "2", "--cameras", "3"].map(String::from).to_vec()];
    let shelf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets/shelf");
    if shelf.exists() {
        scenes.push(["--scene", shelf.to_str().unwrap(), "--frames-range", "300..305"].map(String::from).to_vec());
    } else if std::env::var("POSEFUSE_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("POSEFUSE_REQUIRE_DATA=1 but {} is missing", shelf.display());
    }
    // Every schedule: the contract is the engines', whichever order BP runs in.
    let runs = scenes.iter().flat_map(|scene| {
        ["sweep", "parallel", "flooding"].map(|schedule| [&["verify", "--schedule", schedule, "--hypotheses", "16", "--json"].map(String::from)[..], scene].concat())
    });
    for args in runs {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = posefuse(&args, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        if !require && err.contains("no GPU adapter") {
            // Without an adapter verify cannot compare; it says so in one line and fails.
            assert!(!o.status.success() && err.trim().lines().count() == 1, "{args:?}: {err}");
            eprintln!("not compared: {err}");
            continue;
        }
        assert!(o.status.success(), "{args:?}: {err}\n{}", String::from_utf8_lossy(&o.stdout));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let a = &v["agreement"];
        assert_eq!(v["passed"], true, "{v}");
        assert!(a["variables"].as_u64().unwrap() > 100, "{v}");
        assert_eq!(a["differing"], 0, "{v}");
        assert!(a["belief"].as_f64().unwrap() <= v["tolerances"]["belief"].as_f64().unwrap(), "{v}");
    }
}

/// A keypoint folder with no frame rate beside it: a notice says 25 fps is assumed, and
/// `--quiet` silences it (and the progress bar, which is also off when stdout is a pipe).
#[test]
fn quiet_silences_notices_and_progress() {
    let dir = tmp("quiet");
    let scene = posefuse::input::synth::generate(&posefuse::input::synth::SynthConfig { people: 1, cameras: 3, frames: 6, ..Default::default() });
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("Calib.toml"), posefuse::input::calib_toml::to_string(&scene.cameras)).unwrap();
    for (c, frames) in scene.detections.iter().enumerate() {
        let cdir = dir.join(format!("det/cam{c}_json"));
        std::fs::create_dir_all(&cdir).unwrap();
        for (f, dets) in frames.iter().enumerate() {
            // COCO-17 through the OpenPose layout: ankles .. wrists, no head.
            let src = [16, 14, 12, 11, 13, 15, 10, 8, 6, 5, 7, 9];
            let people: Vec<serde_json::Value> = dets
                .iter()
                .map(|d| {
                    let mut kp = vec![0.0f32; 51];
                    for (j, &s) in src.iter().enumerate() {
                        kp[3 * s..3 * s + 3].copy_from_slice(&d.joints[j]);
                    }
                    serde_json::json!({"pose_keypoints_2d": kp})
                })
                .collect();
            std::fs::write(cdir.join(format!("f_{f}.json")), serde_json::json!({"people": people}).to_string()).unwrap();
        }
    }
    let (calib, det, out) = (dir.join("Calib.toml"), dir.join("det"), dir.join("poses.json"));
    let args = ["reconstruct", "--calib", calib.to_str().unwrap(), "--detections", det.to_str().unwrap(), "--out", out.to_str().unwrap(), "--hypotheses", "16", "--backend", "cpu"];
    let loud = posefuse(&args, &[]);
    assert!(loud.status.success(), "{}", String::from_utf8_lossy(&loud.stderr));
    assert!(String::from_utf8_lossy(&loud.stderr).contains("assuming 25 fps"), "{}", String::from_utf8_lossy(&loud.stderr));
    let mut q = args.to_vec();
    q.push("--quiet");
    let quiet = posefuse(&q, &[]);
    assert!(quiet.status.success());
    assert_eq!(String::from_utf8_lossy(&quiet.stderr), "");
    // The same summary, but for the seconds each stage took.
    let summary = |o: &std::process::Output| String::from_utf8_lossy(&o.stdout).lines().filter(|l| !l.trim_start().starts_with("seconds:")).map(String::from).collect::<Vec<_>>();
    assert_eq!(summary(&loud), summary(&quiet));
    assert!(summary(&quiet).iter().any(|l| l.contains("written:")), "{:?}", summary(&quiet));
}

/// A given `--up` that the reconstruction's torsos contradict is warned about (the built-in
/// scene is z up); the right one is not.
#[test]
fn an_up_the_torsos_contradict_is_warned_about() {
    let dir = tmp("up");
    for (up, warned) in [("-z", true), ("z", false)] {
        let mut args = vec!["reconstruct", "--up", up, "--out-dir", dir.to_str().unwrap()];
        args.extend_from_slice(SMALL);
        let o = posefuse(&args, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(stderr.contains("degrees from the up the reconstruction shows"), warned, "--up {up}: {stderr}");
    }
}
