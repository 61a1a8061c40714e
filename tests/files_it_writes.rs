//! What posefuse promises about the files it writes and removes, tried as a careless or hostile
//! user would, against the binary on a generated keypoint recording (`common::recording`): links
//! planted where it writes, a record naming files it did not write, batch entries that write
//! into one another, an `--out` that is an export's file, a second writer, and bad options
//! whose messages must be one line naming the culprit. Each case asserts that no file outside
//! what posefuse wrote changed. (A rename that fails halfway through a commit is tried in the
//! library's own tests, `output::outputs::tests`: nothing outside the process can make one
//! rename of a run fail and not the others.)

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_posefuse");

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-files-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `posefuse reconstruct` on the recording in `root` (small and quick), into `root/out`
/// unless the arguments name an `--out-dir`.
fn reconstruct(root: &Path, args: &[&str]) -> Output {
    let mut all = vec!["reconstruct", "--calib", "Calib.toml", "--detections", "pose", "--hypotheses", "16", "--backend", "cpu", "--fps", "25"];
    if !args.contains(&"--out-dir") {
        all.extend(["--out-dir", "out"]);
    }
    all.extend_from_slice(args);
    Command::new(BIN).args(&all).current_dir(root).env("NODEVICE_SELECT", "1").output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A failed run: exit 1, one `posefuse: error:` line naming `culprit`.
fn assert_refused(o: &Output, culprit: &str, what: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "{what}: {err}");
    assert!(err.starts_with("posefuse: error:") && err.lines().count() == 1 && err.contains(culprit), "{what}: {err:?} is not one line naming {culprit:?}");
}

#[cfg(unix)]
#[test]
fn nothing_is_written_through_a_link() {
    use std::os::unix::fs::symlink;
    let root = fresh("links");
    recording(&root);
    let outside = fresh("links-outside");
    let victim = outside.join("victim.txt");
    std::fs::write(&victim, "the user's").unwrap();
    std::fs::create_dir_all(root.join("out")).unwrap();
    // The temporaries' names of the next few hundred processes, the record, an output and a
    // sub-folder, each a link to outside.
    let next = std::process::id();
    for pid in next..next + 300 {
        for n in 0..3 {
            for name in ["poses.json", "poses.csv", ".posefuse-written"] {
                symlink(&victim, root.join(format!("out/.{name}.posefuse-{pid}-{n}.tmp"))).unwrap();
            }
        }
    }
    symlink(&victim, root.join("out/.posefuse-written")).unwrap();
    symlink(&victim, root.join("out/poses.json")).unwrap();
    symlink(&outside, root.join("out/elsewhere")).unwrap();
    let o = reconstruct(&root, &["--export", "json,csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["poses.json", "poses.csv", ".posefuse-written"] {
        assert!(std::fs::symlink_metadata(root.join("out").join(name)).unwrap().is_file(), "{name} is a file of the output folder, not a link");
    }
    // A file named inside the output folder whose folder is a link out of it.
    let o = reconstruct(&root, &["--out", "out/elsewhere/poses.json"]);
    assert_refused(&o, "out/elsewhere/poses.json", "--out through a link out of the output folder");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "the user's");
    assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 1, "nothing was made outside");

    // live appends only to a file of its own.
    std::fs::create_dir_all(root.join("live")).unwrap();
    symlink(&victim, root.join("live/poses.jsonl")).unwrap();
    let o = Command::new(BIN).args(["live", "--calib", "Calib.toml", "--detections", "pose", "--fps", "25", "--hypotheses", "16", "--until", "3", "--idle", "5", "--out-dir", "live"]).current_dir(&root).output().unwrap();
    assert_refused(&o, "poses.jsonl: is a link", "live into a poses.jsonl that is a link");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "the user's");
    std::fs::remove_dir_all(&root).unwrap();
    std::fs::remove_dir_all(&outside).unwrap();
}

#[test]
fn only_files_still_as_posefuse_wrote_them_are_removed() {
    let root = fresh("record");
    recording(&root);
    assert!(reconstruct(&root, &["--export", "json,csv,trc"]).status.success());
    let out = root.join("out");
    let trc: Vec<PathBuf> = std::fs::read_dir(&out).unwrap().flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "trc")).collect();
    assert!(trc.len() >= 2, "{trc:?}");
    // An export the user edited since, a file that looks like a dead run's temporary, and a
    // record that names a user's file.
    std::fs::write(&trc[0], "edited by the user").unwrap();
    std::fs::write(out.join(".notes.posefuse-999999.tmp"), "the user's").unwrap();
    std::fs::write(out.join("notes.txt"), "the user's").unwrap();
    let record = std::fs::read_to_string(out.join(".posefuse-written")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&record).unwrap();
    v["files"]["notes.txt"] = serde_json::json!({"bytes": 10, "crc32": 1});
    std::fs::write(out.join(".posefuse-written"), v.to_string()).unwrap();
    let o = reconstruct(&root, &["--export", "json"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let edited = trc[0].file_name().unwrap().to_str().unwrap();
    assert!(err.contains(&format!("kept a file that an earlier run wrote and this one does not, as it changed since (or an older posefuse wrote it): {edited}")) || err.contains(edited), "{err}");
    assert_eq!(std::fs::read_to_string(&trc[0]).unwrap(), "edited by the user");
    assert!(!trc[1].exists(), "an export posefuse wrote and did not write again is removed");
    assert!(!out.join("poses.csv").exists());
    for name in [".notes.posefuse-999999.tmp", "notes.txt"] {
        assert_eq!(std::fs::read_to_string(out.join(name)).unwrap(), "the user's", "{name}");
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn batch_entries_that_write_into_one_another_are_refused_before_any_runs() {
    let root = fresh("batch");
    recording(&root);
    let calib = root.join("Calib.toml");
    let pose = root.join("pose");
    let entry = |out: &str| format!("[[recording]]\ncalib = {calib:?}\ndetections = {pose:?}\nout_dir = {out:?}\n");
    #[cfg(unix)]
    std::os::unix::fs::symlink(root.join("a"), root.join("a-link")).unwrap();
    let cases = [
        (entry("a") + &entry(&pose.join("cam0_json").display().to_string()), "inside what entry 0"),
        (entry("a") + &entry(if cfg!(unix) { "a-link" } else { "a" }), "both write"),
    ];
    for (k, (manifest, says)) in cases.iter().enumerate() {
        let path = root.join(format!("m{k}.toml"));
        std::fs::write(&path, format!("options = [\"--fps\", \"25\", \"--hypotheses\", \"16\"]\n{manifest}")).unwrap();
        let before = snapshot(&root);
        let o = Command::new(BIN).args(["batch", "--manifest", path.to_str().unwrap()]).current_dir(&root).output().unwrap();
        assert_refused(&o, says, manifest);
        assert!(stderr(&o).contains("entry 0") && stderr(&o).contains("entry 1"), "both entries named: {}", stderr(&o));
        assert_eq!(snapshot(&root), before, "nothing written: {manifest}");
        assert!(!root.join("a").exists());
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn an_out_that_is_an_exports_file_is_refused() {
    let root = fresh("out-twice");
    recording(&root);
    assert!(reconstruct(&root, &["--export", "json,csv"]).status.success());
    let before = snapshot(&root);
    let o = reconstruct(&root, &["--export", "json,csv", "--out", "out/poses.csv"]);
    assert_refused(&o, "writes this file twice", "--out naming the CSV export");
    assert_eq!(snapshot(&root), before);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_second_writer_into_a_folder_is_refused() {
    let root = fresh("lock");
    recording(&root);
    assert!(reconstruct(&root, &[]).status.success());
    let before = snapshot(&root);
    // Held as a first run holds it: the lock, not a process id, says a writer is alive.
    let lock = std::fs::OpenOptions::new().write(true).open(root.join("out/.posefuse-lock")).unwrap();
    lock.lock().unwrap();
    for o in [reconstruct(&root, &["--export", "json,csv"]), Command::new(BIN).args(["live", "--calib", "Calib.toml", "--detections", "pose", "--fps", "25", "--until", "3", "--out-dir", "out"]).current_dir(&root).output().unwrap()] {
        assert_refused(&o, "another posefuse run is writing this folder", "a second writer");
    }
    assert_eq!(snapshot(&root), before);
    drop(lock);
    assert!(reconstruct(&root, &["--export", "json,csv"]).status.success());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn each_message_is_one_line_naming_its_culprit() {
    let root = fresh("messages");
    recording(&root);
    std::fs::write(root.join("missing-out-dir.toml"), "[[recording]]\nscene = \"s\"\n").unwrap();
    let mut twins = std::fs::read_to_string(root.join("Calib.toml")).unwrap();
    twins = twins.replace("name = \"cam1\"", "name = \"cam0\"");
    std::fs::write(root.join("twins.toml"), twins).unwrap();
    // Every keypoint's confidence negative.
    let negative = root.join("negative");
    for e in std::fs::read_dir(root.join("pose")).unwrap().flatten() {
        let dir = negative.join(e.file_name());
        std::fs::create_dir_all(&dir).unwrap();
        for f in std::fs::read_dir(e.path()).unwrap().flatten() {
            let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(f.path()).unwrap()).unwrap();
            for p in v["people"].as_array_mut().unwrap() {
                let kp = p["pose_keypoints_2d"].as_array_mut().unwrap();
                for c in kp.iter_mut().skip(2).step_by(3) {
                    *c = serde_json::json!(-0.5);
                }
            }
            std::fs::write(dir.join(f.file_name()), v.to_string()).unwrap();
        }
    }
    let cases: &[(&[&str], &str)] = &[
        (&["batch", "--manifest", "missing-out-dir.toml"], "line 1, column 1: missing field `out_dir`"),
        (&["reconstruct", "--calib"], "--calib"),
        (&["reconstruct", "--no-such-option"], "--no-such-option"),
        (&["reconstruct", "--scene", "a\nb"], "a\\nb"),
        (&["reconstruct", "--calib", "no-such-calib.toml", "--detections", "pose", "--fps", "25"], "no-such-calib.toml: No such file"),
        (&["reconstruct", "--calib", "twins.toml", "--detections", "pose", "--fps", "25"], "two cameras are named \"cam0\""),
        (&["reconstruct", "--calib", "Calib.toml", "--detections", "negative", "--fps", "25", "--out-dir", "o2"], "confidence 0 or less"),
    ];
    for (args, culprit) in cases {
        let o = Command::new(BIN).args(*args).current_dir(&root).env("NODEVICE_SELECT", "1").output().unwrap();
        let err = stderr(&o);
        let last = err.lines().last().unwrap_or("");
        assert!(!o.status.success() && last.starts_with("posefuse: error:") && last.contains(culprit), "{args:?}: {err:?}");
        assert_eq!(err.lines().filter(|l| l.contains("error")).count(), 1, "{args:?}: {err:?}");
        assert!(!err.contains("\n  ") && !err.contains("Usage:"), "{args:?}: one line, no usage block: {err:?}");
    }
    // posefuse's own --quiet among batch's shared options is understood, not refused.
    let calib = root.join("Calib.toml");
    let pose = root.join("pose");
    std::fs::write(root.join("m.toml"), format!("[[recording]]\ncalib = {calib:?}\ndetections = {pose:?}\nout_dir = \"b\"\n")).unwrap();
    let o = Command::new(BIN).args(["batch", "--manifest", "m.toml", "--", "--quiet", "--fps", "25", "--hypotheses", "16"]).current_dir(&root).output().unwrap();
    assert!(o.status.success() && !stderr(&o).contains("posefuse: ["), "{}", stderr(&o));
    std::fs::remove_dir_all(&root).unwrap();
}
