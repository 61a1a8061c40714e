//! The transaction's promises on a real folder: all or nothing when a rename fails, a killed
//! run's journal undone, and only posefuse's unchanged files removed.

use super::*;

fn folder(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-outputs-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every file of `dir` with its bytes.
fn contents(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir).unwrap().flatten().map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap_or_default())).collect()
}

fn run(dir: &Path, files: &[(&str, &str)], fail_rename_at: Option<usize>) -> Result<Vec<PathBuf>> {
    let mut out = Outputs::new(&InputPaths::default());
    out.fail_rename_at = fail_rename_at;
    out.own(dir)?;
    for (name, text) in files {
        out.stage(&dir.join(name), text.as_bytes())?;
    }
    out.commit()
}

#[test]
fn a_rename_that_fails_puts_every_old_file_back() {
    let dir = folder("all-or-nothing");
    run(&dir, &[("a.json", "old a"), ("b.csv", "old b"), ("c.trc", "old c")], None).unwrap();
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    let before = contents(&dir);
    // The third rename of four fails: two new files are in place by then, one is new.
    for at in [0, 2, 3, 4] {
        let err = run(&dir, &[("a.json", "new a"), ("b.csv", "new b"), ("d.bvh", "new d"), ("c.trc", "new c")], Some(at)).unwrap_err();
        assert!(err.to_string().contains(dir.to_str().unwrap()), "{err}");
        assert_eq!(contents(&dir), before, "a failure at rename {at} left the folder changed");
    }
    // And then the run goes through, c.trc of the old record (not written again) removed.
    run(&dir, &[("a.json", "new a"), ("d.bvh", "new d")], None).unwrap();
    let after = contents(&dir);
    assert_eq!(after["a.json"], b"new a");
    assert!(!after.contains_key("c.trc") && !after.contains_key("b.csv") && after["notes.txt"] == b"mine");
    assert!(after.keys().all(|k| !k.ends_with(".tmp") && !k.ends_with(".old") && k != record::JOURNAL), "{:?}", after.keys());
}

#[test]
fn only_files_still_as_posefuse_wrote_them_are_removed() {
    let dir = folder("record");
    run(&dir, &[("poses.json", "p"), ("person_1.trc", "one"), ("person_2.trc", "two")], None).unwrap();
    std::fs::write(dir.join("person_2.trc"), "edited by the user").unwrap();
    // A user's file that looks like a dead run's temporary.
    std::fs::write(dir.join(".notes.posefuse-999999.tmp"), "mine").unwrap();
    run(&dir, &[("poses.json", "p2")], None).unwrap();
    let after = contents(&dir);
    assert!(!after.contains_key("person_1.trc"), "unchanged since written: removed");
    assert_eq!(after["person_2.trc"], b"edited by the user");
    assert_eq!(after[".notes.posefuse-999999.tmp"], b"mine");
    // A record naming a user's file (hand-edited, or an older posefuse's list of names).
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    std::fs::write(dir.join(RECORD), "poses.json\nnotes.txt\n").unwrap();
    run(&dir, &[("poses.json", "p3")], None).unwrap();
    assert_eq!(std::fs::read(dir.join("notes.txt")).unwrap(), b"mine");
}

#[test]
fn a_killed_runs_journal_is_undone_by_the_next() {
    let dir = folder("journal");
    run(&dir, &[("poses.json", "old")], None).unwrap();
    // As a run killed between its renames leaves it: the old file as a backup, the new one
    // in place, a new file where there was none, a temporary not yet renamed.
    std::fs::rename(dir.join("poses.json"), dir.join(".poses.json.posefuse-7-1.old")).unwrap();
    std::fs::write(dir.join("poses.json"), "new").unwrap();
    std::fs::write(dir.join("poses.csv"), "new csv").unwrap();
    std::fs::write(dir.join(".poses.bvh.posefuse-7-2.tmp"), "half").unwrap();
    let lines = [
        serde_json::to_string(&Entry::Temporary(".poses.bvh.posefuse-7-2.tmp".into())).unwrap(),
        serde_json::to_string(&Entry::Backup { backup: ".poses.json.posefuse-7-1.old".into(), of: "poses.json".into() }).unwrap(),
        serde_json::to_string(&Entry::New { name: "poses.csv".into(), written: Written::of(b"new csv") }).unwrap(),
    ];
    std::fs::write(dir.join(record::JOURNAL), lines.join("\n") + "\n").unwrap();
    let mut out = Outputs::new(&InputPaths::default());
    out.own(&dir).unwrap();
    drop(out);
    let after = contents(&dir);
    assert_eq!(after["poses.json"], b"old");
    assert!(after.keys().all(|k| k == "poses.json" || k == RECORD || k == super::super::lock::LOCK), "{:?}", after.keys());
}

#[test]
fn temporaries_are_never_opened_through_a_planted_link() {
    let dir = folder("links");
    let outside = folder("links-outside").join("victim");
    std::fs::write(&outside, "untouched").unwrap();
    #[cfg(unix)]
    for n in 0..900 {
        let _ = std::os::unix::fs::symlink(&outside, dir.join(format!(".poses.json.posefuse-{}-{n}.tmp", std::process::id())));
    }
    run(&dir, &[("poses.json", "ours")], None).unwrap();
    assert_eq!(std::fs::read(&outside).unwrap(), b"untouched");
    assert!(std::fs::symlink_metadata(dir.join("poses.json")).unwrap().is_file());
}

#[test]
fn a_second_writer_is_refused_while_the_first_holds_the_folder() {
    let dir = folder("lock");
    let mut first = Outputs::new(&InputPaths::default());
    first.own(&dir).unwrap();
    let err = run(&dir, &[("poses.json", "second")], None).unwrap_err().to_string();
    assert!(err.contains("another posefuse run is writing this folder") && err.contains(dir.to_str().unwrap()), "{err}");
    first.stage(&dir.join("poses.json"), b"first").unwrap();
    first.commit().unwrap();
    run(&dir, &[("poses.json", "second")], None).unwrap();
}
