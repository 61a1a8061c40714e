//! `posefuse batch`: the recordings of a manifest (`posefuse::modes::batch`), this shard's share,
//! one after the other; an entry whose outputs exist with the same options is skipped, a
//! failed one reported while the rest go on. Each entry's `reconstruct` writes its files as one
//! transaction (a killed job leaves the old files or none), then its record
//! (`posefuse-batch.json`: options hash, arguments, summary, seconds, shard), the last file
//! written: an entry without a record is not done.

use anyhow::Result;
use clap::{Args, CommandFactory, FromArgMatches, Parser};
use posefuse::modes::batch::{Entry, RECORD, Shard};
use serde_json::{Value, json};
use std::path::PathBuf;

#[derive(Args)]
pub struct BatchArgs {
    /// The manifest: TOML ([[recording]] entries) or CSV (`*.csv`, a header row and a row per
    /// recording); docs/cluster.md shows both.
    #[arg(long)]
    manifest: PathBuf,
    /// This process's shard "I/N": it runs entry k when k mod N == I. Default: from Slurm's
    /// SLURM_ARRAY_TASK_ID / _MIN / _COUNT, or Kubernetes' JOB_COMPLETION_INDEX with
    /// --shard-count, else every entry.
    #[arg(long, value_parser = posefuse::modes::batch::parse_shard)]
    shard: Option<(usize, usize)>,
    /// The number of shards where the scheduler does not say (a Kubernetes Indexed Job's
    /// completions).
    #[arg(long)]
    shard_count: Option<usize>,
    /// Run the entries again even where their outputs exist with the same options.
    #[arg(long)]
    force: bool,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print the batch's summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// `reconstruct` options for every entry, after `--` (e.g. `-- --export json,csv`).
    #[arg(last = true, allow_hyphen_values = true)]
    shared: Vec<String>,
}

/// An entry's command line, parsed as `reconstruct` parses its own.
#[derive(Parser)]
#[command(name = "reconstruct")]
struct EntryArgs {
    #[command(flatten)]
    args: super::reconstruct::ReconstructArgs,
}

/// The record of an earlier run of `entry` with the same options whose files all exist.
fn done_before(entry: &Entry) -> Option<Value> {
    let record: Value = serde_json::from_str(&std::fs::read_to_string(entry.out_dir.join(RECORD)).ok()?).ok()?;
    let same = record["options_hash"] == entry.options_hash();
    let files = record["summary"]["written"].as_array()?;
    (same && files.iter().all(|f| f.as_str().is_some_and(|p| std::path::Path::new(p).exists()))).then_some(record)
}

fn parse_entry(entry: &Entry) -> Result<EntryArgs> {
    parse_entry_with(&mut EntryArgs::command(), entry)
}

/// `parse_entry` with a command built once (building it is most of a parse's cost).
fn parse_entry_with(command: &mut clap::Command, entry: &Entry) -> Result<EntryArgs> {
    let args = std::iter::once("reconstruct".to_string()).chain(entry.args.iter().cloned());
    let parsed = command.try_get_matches_from_mut(args).and_then(|m| EntryArgs::from_arg_matches(&m));
    parsed.map_err(|e| anyhow::anyhow!("its options: {}", super::clap_message(&e)))
}

/// `outputs::resolved`, each folder resolved once: a manifest's entries share their folders.
fn resolved_in(cache: &mut std::collections::HashMap<PathBuf, PathBuf>, path: &std::path::Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    match (abs.parent(), abs.file_name()) {
        (Some(dir), Some(name)) if !std::fs::symlink_metadata(&abs).is_ok_and(|m| m.file_type().is_symlink()) => {
            let dir = cache.entry(dir.to_path_buf()).or_insert_with(|| posefuse::output::outputs::resolved(dir));
            dir.join(name)
        }
        _ => posefuse::output::outputs::resolved(&abs),
    }
}

/// Entries that would write into one another: two writing one folder (named alike or through
/// a link), or one writing into what another reads. Checked over the whole manifest (every
/// shard runs at once), paths resolved, before any entry runs, in one pass over each written
/// path's folders; an entry whose options do not parse fails on its own.
fn check_overlaps(entries: &[Entry]) -> Result<()> {
    use std::collections::HashMap;
    let mut cache = HashMap::new();
    let mut resolved = |p: &std::path::Path| resolved_in(&mut cache, p);
    let mut command = EntryArgs::command();
    let name = |e: &Entry| format!("entry {} ({})", e.index, e.name);
    let (mut written, mut read): (HashMap<PathBuf, &Entry>, HashMap<PathBuf, Vec<&Entry>>) = (HashMap::new(), HashMap::new());
    let mut writes = Vec::new();
    for e in entries {
        let Ok(parsed) = parse_entry_with(&mut command, e) else { continue };
        let (reads, w) = parsed.args.paths();
        for r in reads.files.iter().chain(&reads.folders) {
            read.entry(resolved(r)).or_default().push(e);
        }
        for w in w {
            let w = resolved(&w);
            if let Some(other) = written.insert(w.clone(), e).filter(|o| !std::ptr::eq(*o, e)) {
                anyhow::bail!("{} and {} both write {}: give each entry its own out_dir", name(other), name(e), w.display());
            }
            writes.push((e, w));
        }
    }
    for (e, w) in &writes {
        for r in w.ancestors() {
            if let Some(other) = read.get(r).and_then(|v| v.iter().find(|o| !std::ptr::eq(**o, *e))) {
                anyhow::bail!("{} writes {}, inside what {} reads ({}): give it an out_dir outside the other's input", name(e), w.display(), name(other), r.display());
            }
        }
    }
    Ok(())
}

fn run_entry(entry: &Entry, shard: &Shard) -> Result<Value> {
    let parsed = parse_entry(entry)?;
    let start = std::time::Instant::now();
    let summary = super::reconstruct::reconstruct(parsed.args)?;
    let record = json!({
        "name": entry.name,
        "index": entry.index,
        "options_hash": entry.options_hash(),
        "args": entry.args,
        "shard": format!("{}/{}", shard.index, shard.count),
        "seconds": start.elapsed().as_secs_f64(),
        "summary": summary.to_json(),
    });
    posefuse::output::write_file(&entry.out_dir.join(RECORD), serde_json::to_string_pretty(&record)?.as_bytes())?;
    Ok(record)
}

/// Runs the batch; false when an entry failed.
pub fn run(a: BatchArgs) -> Result<bool> {
    if let Some(t) = a.threads {
        super::set_threads(t)?;
    }
    // posefuse's own global option among the shared ones is understood as given before them.
    let (global, shared): (Vec<String>, Vec<String>) = a.shared.iter().cloned().partition(|s| s == "--quiet" || s == "-q");
    if !global.is_empty() {
        super::QUIET.store(true, std::sync::atomic::Ordering::Relaxed);
        log::set_max_level(log::LevelFilter::Warn);
    }
    let entries = posefuse::modes::batch::read_manifest(&a.manifest, &shared)?;
    check_overlaps(&entries).map_err(|e| anyhow::anyhow!("{}: {e}", a.manifest.display()))?;
    let shard = posefuse::modes::batch::shard(a.shard, a.shard_count, &|v| std::env::var(v).ok())?;
    let mine: Vec<&Entry> = entries.iter().filter(|e| shard.runs(e)).collect();
    log::info!("{}: shard {}/{} ({}): {} of {} entries", a.manifest.display(), shard.index, shard.count, shard.from, mine.len(), entries.len());
    let mut results = Vec::new();
    let (mut done, mut skipped, mut failed) = (0, 0, 0);
    for (k, entry) in mine.iter().enumerate() {
        let what = format!("[{}/{}] {} (entry {})", k + 1, mine.len(), entry.name, entry.index);
        if let Some(record) = done_before(entry).filter(|_| !a.force) {
            log::info!("{what}: skipped, its outputs exist with the same options ({})", entry.out_dir.join(RECORD).display());
            skipped += 1;
            results.push(json!({"name": entry.name, "index": entry.index, "status": "skipped", "record": record}));
            continue;
        }
        match run_entry(entry, &shard) {
            Ok(record) => {
                log::info!("{what}: done in {:.1} s, {} people over {} frames, into {}", record["seconds"].as_f64().unwrap_or(0.0), record["summary"]["people"], record["summary"]["frames"], entry.out_dir.display());
                done += 1;
                results.push(json!({"name": entry.name, "index": entry.index, "status": "done", "record": record}));
            }
            Err(e) => {
                log::error!("{what}: failed: {e:#}");
                failed += 1;
                results.push(json!({"name": entry.name, "index": entry.index, "status": "failed", "error": format!("{e:#}")}));
            }
        }
    }
    if a.json {
        let s = json!({"manifest": a.manifest, "shard": {"index": shard.index, "count": shard.count, "from": shard.from}, "done": done, "skipped": skipped, "failed": failed, "entries": results});
        println!("{s}");
    } else {
        println!("posefuse batch: {} shard {}/{} ({}): {done} done, {skipped} skipped, {failed} failed of {} entries", a.manifest.display(), shard.index, shard.count, shard.from, mine.len());
        for r in results.iter().filter(|r| r["status"] == "failed") {
            println!("  failed: {} (entry {}): {}", r["name"].as_str().unwrap_or(""), r["index"], r["error"].as_str().unwrap_or(""));
        }
    }
    Ok(failed == 0)
}
