//! `posefuse batch` as a cluster runs it: shard processes at once over a manifest of
//! synthetic recordings (`posefuse synth`), a broken entry among them, a rerun (also from the
//! CSV form of the manifest), a scheduler's environment, and a shard killed in the middle of an entry.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_posefuse");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-batch-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn posefuse(args: &[&str], env: &[(&str, &str)]) -> Command {
    let mut c = Command::new(BIN);
    c.args(["--quiet"]).args(args).env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX").envs(env.iter().copied());
    c
}

fn json_of(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

/// Synthetic recordings s0..s{n-1} of `frames` frames in `dir`, and a manifest of them with a
/// broken entry (a scene folder that does not exist) at index 2.
fn setup(dir: &Path, n: usize, frames: usize) -> PathBuf {
    let mut toml = String::from("options = [\"--export\", \"json,csv\", \"--hypotheses\", \"16\"]\n");
    for k in 0..n {
        if k == 2 {
            toml += "[[recording]]\nname = \"broken\"\nscene = \"no-such-scene\"\nout_dir = \"out/broken\"\n";
        }
        let s = dir.join(format!("s{k}"));
        let st = posefuse(&["synth", "--out", s.to_str().unwrap(), "--frames", &frames.to_string(), "--scene-seed", &(k + 1).to_string()], &[]).status().unwrap();
        assert!(st.success());
        toml += &format!("[[recording]]\nscene = \"s{k}\"\nout_dir = \"out/s{k}\"\n");
    }
    let m = dir.join("manifest.toml");
    std::fs::write(&m, toml).unwrap();
    m
}

/// `reconstruct` alone on recording `k`, with the manifest's options: its poses.json.
fn single(dir: &Path, k: usize) -> Vec<u8> {
    let out = dir.join(format!("single{k}"));
    let st = posefuse(&["reconstruct", "--export", "json,csv", "--hypotheses", "16", "--scene", dir.join(format!("s{k}")).to_str().unwrap(), "--out-dir", out.to_str().unwrap()], &[]).output().unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    std::fs::read(out.join("poses.json")).unwrap()
}

fn status_of(summary: &Value) -> Vec<(u64, String)> {
    summary["entries"].as_array().unwrap().iter().map(|e| (e["index"].as_u64().unwrap(), e["status"].as_str().unwrap().to_string())).collect()
}

#[test]
fn shards_at_once_run_every_entry_once_and_a_broken_one_fails_alone() {
    let dir = tmp("shards");
    let m = setup(&dir, 4, 20);
    let manifest = m.to_str().unwrap();
    // Two shard processes at the same time, as a job array starts them.
    let children: Vec<_> = (0..2).map(|i| posefuse(&["batch", "--manifest", manifest, "--shard", &format!("{i}/2"), "--json", "--threads", "1"], &[]).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap()).collect();
    let outs: Vec<Output> = children.into_iter().map(|c| c.wait_with_output().unwrap()).collect();
    let (s0, s1) = (json_of(&outs[0]), json_of(&outs[1]));
    // Entries 0, 2 (broken), 4 in shard 0; 1, 3 in shard 1.
    assert_eq!(status_of(&s0), [(0, "done".into()), (2, "failed".into()), (4, "done".into())]);
    assert_eq!(status_of(&s1), [(1, "done".into()), (3, "done".into())]);
    assert!(!outs[0].status.success() && outs[1].status.success(), "the shard with the broken entry fails, the other does not");
    let error = s0["entries"][1]["error"].as_str().unwrap();
    assert!(error.contains("no-such-scene"), "{error}");
    // Every recording once, with the outputs of a run on its own.
    for (k, shard) in [(0, "0/2"), (1, "1/2"), (2, "1/2"), (3, "0/2")] {
        let out = dir.join(format!("out/s{k}"));
        let record: Value = serde_json::from_str(&std::fs::read_to_string(out.join("posefuse-batch.json")).unwrap()).unwrap();
        assert_eq!(record["shard"], shard, "s{k}");
        assert_eq!(std::fs::read(out.join("poses.json")).unwrap(), single(&dir, k), "s{k}");
    }
    assert!(!dir.join("out/broken").join("poses.json").exists());

    // Rerun: what is done is skipped, the broken entry fails again.
    let again = posefuse(&["batch", "--manifest", manifest, "--json"], &[]).output().unwrap();
    let s = json_of(&again);
    assert_eq!((s["done"].as_u64(), s["skipped"].as_u64(), s["failed"].as_u64()), (Some(0), Some(4), Some(1)));
    // The same recordings as a CSV manifest, the shared options after `--`: the same entries.
    let csv = dir.join("manifest.csv");
    std::fs::write(&csv, (0..4).fold("scene,out_dir\n".to_string(), |t, k| t + &format!("s{k},out/s{k}\n"))).unwrap();
    let as_csv = posefuse(&["batch", "--manifest", csv.to_str().unwrap(), "--json", "--", "--export", "json,csv", "--hypotheses", "16"], &[]).output().unwrap();
    let s = json_of(&as_csv);
    assert!(as_csv.status.success());
    assert_eq!((s["done"].as_u64(), s["skipped"].as_u64()), (Some(0), Some(4)));
    // A Slurm array task 2 of tasks 1..2 is shard 1 of 2; a changed option reruns an entry.
    std::fs::write(&m, std::fs::read_to_string(&m).unwrap().replace("\"16\"]", "\"16\", \"--iterations\", \"3\"]")).unwrap();
    let slurm = posefuse(&["batch", "--manifest", manifest, "--json"], &[("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_COUNT", "2")]).output().unwrap();
    let s = json_of(&slurm);
    assert_eq!(s["shard"]["from"], "slurm");
    assert_eq!(status_of(&s), [(1, "done".into()), (3, "done".into())]);
    let k8s = posefuse(&["batch", "--manifest", manifest, "--json"], &[("JOB_COMPLETION_INDEX", "0")]).output().unwrap();
    assert!(!k8s.status.success() && String::from_utf8_lossy(&k8s.stderr).contains("--shard-count"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_shard_killed_in_an_entry_finishes_it_when_rerun() {
    let dir = tmp("killed");
    let m = setup(&dir, 1, 200);
    let manifest = m.to_str().unwrap();
    // Not --quiet: its notices say when the shard starts.
    let mut child = Command::new(BIN).args(["batch", "--manifest", manifest, "--threads", "1"]).env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    // Killed as soon as the shard has said which entries it runs (its entry starts after that
    // line): the entry of 200 frames takes seconds, the kill a moment.
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("entries") {
        line.clear();
        assert!(std::io::BufRead::read_line(&mut stderr, &mut line).unwrap() > 0, "the shard ended before saying its entries");
    }
    let still_running = child.try_wait().unwrap().is_none();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(still_running, "the shard finished before it was killed");
    let out = dir.join("out/s0");
    assert!(!out.join("posefuse-batch.json").exists(), "a killed entry has no record");
    let rerun = posefuse(&["batch", "--manifest", manifest, "--json"], &[]).output().unwrap();
    assert_eq!(status_of(&json_of(&rerun)), [(0, "done".into())]);
    assert_eq!(std::fs::read(out.join("poses.json")).unwrap(), single(&dir, 0));
    let stray: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with(".tmp")).collect();
    assert!(stray.is_empty(), "{stray:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
