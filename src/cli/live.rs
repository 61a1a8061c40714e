//! `posefuse live`: follow a keypoint folder while a detector writes it, and append each frame's
//! poses to `poses.jsonl` as soon as they are final: `--latency` frames behind the newest frame
//! every camera has delivered (`posefuse::modes::live::Arrivals`). Each step reconstructs a sliding
//! window (`posefuse::modes::live::Window`): `--context` frames already written (their identities carry over, as between the
//! batch pipeline's windows), the frames that become final, and the newer ones as look-ahead.
//! At the end (`--until`, `--idle`, Ctrl-C) every frame that has arrived is final and written.
//! Rerun on the same `--out-dir`, it resumes after the last frame written.
//!
//! Unlike `reconstruct`, tracking here cannot wait for a person's whole track: short tracks
//! are kept (a person who has just walked in is written at once); skeletons that are not a
//! person are still left out.

use super::MethodArgs;
use anyhow::{Context, Result};
use clap::Args;
use posefuse::PoseFrame;
use posefuse::bp::Backend;
use posefuse::input::{Input, Keypoints};
use posefuse::modes::live::{Arrivals, Window};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct LiveArgs {
    /// The calibration (any format `reconstruct --calib` reads).
    #[arg(long)]
    calib: PathBuf,
    /// The keypoint folder the detector writes (one sub-folder per camera, one file per frame).
    #[arg(long)]
    detections: PathBuf,
    /// Frames per second (default: from the folder's metadata, else 25).
    #[arg(long)]
    fps: Option<f32>,
    /// Where poses.jsonl goes: one line per frame, as poses.json's `frames` lines.
    #[arg(long, default_value = "posefuse-live")]
    out_dir: PathBuf,
    /// Frames a frame waits behind the newest complete one before its poses are final (the
    /// temporal prior's look-ahead). Default: half a second of frames, where more look-ahead
    /// stops bringing the poses closer to `reconstruct`'s (measured: README).
    #[arg(long)]
    latency: Option<usize>,
    /// Frames already written that each step reconstructs again, for the temporal prior and
    /// the identities.
    #[arg(long, default_value_t = 16)]
    context: usize,
    /// Seconds a frame waits for a camera's file before it is processed without it.
    #[arg(long, default_value_t = 2.0, value_parser = super::parse_seconds)]
    camera_timeout: f64,
    /// Stop once this frame is written.
    #[arg(long)]
    until: Option<usize>,
    /// Stop after this many seconds without a new file (at the start: without a camera
    /// folder in --detections, an error).
    #[arg(long, default_value_t = 10.0, value_parser = super::parse_seconds)]
    idle: f64,
    /// Also append poses.csv (Anipose's columns, as reconstruct's csv export; one row per
    /// person and frame as it is written, `_error` and `_ncams` NaN).
    #[arg(long)]
    csv: bool,
    /// Worker threads of the CPU engine (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Which engine runs the data term and BP (as reconstruct's --backend).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    backend: Backend,
    /// Print the summary on exit as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    method: MethodArgs,
}

/// The frames `poses.jsonl` already holds: (last frame, its last `context` frames' poses, the
/// next free id). A last line cut short (a killed run) is removed.
fn resume(path: &std::path::Path, context: usize) -> Result<(Option<usize>, Vec<PoseFrame>, usize)> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok((None, Vec::new(), 0)) };
    let whole = text.rfind('\n').map_or(0, |i| i + 1);
    if whole < text.len() {
        log::warn!("{}: its last line was cut short (a run that was stopped); removed", path.display());
        posefuse::output::open_in_place(path)?.set_len(whole as u64)?;
    }
    let mut frames = Vec::new();
    for (n, line) in text[..whole].lines().enumerate() {
        frames.push(posefuse::output::poses_json::parse_frame_line(line).map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), n + 1))?);
    }
    let next_id = frames.iter().flat_map(|f| f.1.iter().map(|p| p.person + 1)).max().unwrap_or(0);
    let last = frames.last().map(|f| f.0);
    let tail = frames[frames.len().saturating_sub(context)..].iter().flat_map(|f| f.1.clone()).collect();
    Ok((last, tail, next_id))
}

/// poses.csv for appending: its header written when new; rows after frame `last` (what a
/// stopped run wrote beyond poses.jsonl's last line) and a cut last row removed.
fn open_csv(path: &std::path::Path, last: Option<usize>) -> Result<std::fs::File> {
    let header = posefuse::output::export::csv_header();
    // Refused where it is a link, before anything is read or rewritten.
    drop(posefuse::output::open_append(path, true)?);
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let whole = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    let mut keep = String::from(&header);
    for line in whole.lines().skip(1).filter(|_| text.starts_with(&header)) {
        let frame = line.rsplit(',').nth(1).and_then(|f| f.parse::<usize>().ok());
        if frame.is_some_and(|f| last.is_some_and(|l| f <= l)) {
            keep.push_str(line);
            keep.push('\n');
        }
    }
    if keep != text {
        posefuse::output::write_file(path, keep.as_bytes())?;
    }
    Ok(posefuse::output::open_append(path, false)?)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted.get(((sorted.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN)
}

pub fn run(a: LiveArgs) -> Result<()> {
    if let Some(t) = a.threads {
        super::set_threads(t)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    let fps = posefuse::input::keypoint_fps(a.fps, &a.detections)?;
    let latency = a.latency.unwrap_or((fps / 2.0).round() as usize);
    let mut cfg = a.method.config(fps);
    // Tracks are written as they grow: none is too short to be a person yet.
    cfg.tracking.min_duration_s = 0.0;
    cfg.check()?;
    let input = Input::Keypoints(Keypoints { calib: a.calib.clone(), detections: a.detections.clone(), heatmaps: None, raw_heatmaps: false, part_candidates: false, fps: Some(fps), map_scale: posefuse::input::datasets::VIDEO_MAP_SCALE, peak_sigma_px: posefuse::input::datasets::VIDEO_SIGMA_PX });
    let mut outputs = posefuse::output::outputs::Outputs::new(&input.paths());
    // Held for the whole run: one writer appends to the folder's files at a time.
    outputs.own(&a.out_dir)?;
    let path = a.out_dir.join("poses.jsonl");
    outputs.check(&path, false)?;
    // Opened before it is read, so that a link there is refused before anything is done.
    let jsonl = posefuse::output::open_append(&path, true)?;
    let (last, tail, next_id) = resume(&path, a.context)?;
    if let Some(l) = last {
        log::info!("{}: resuming after frame {l}", path.display());
    }
    if let (Some(u), Some(l)) = (a.until, last) {
        if l >= u {
            println!("posefuse live: {} already holds frame {u} (--until): nothing to do", path.display());
            return Ok(());
        }
    }
    let mut window = Window::new(latency, a.context, a.until, last, tail, next_id);
    let mut sink = Sink {
        jsonl,
        csv: if a.csv { Some(open_csv(&a.out_dir.join("poses.csv"), last)?) } else { None },
    };
    let mut engine = posefuse::bp::open_engine(a.backend)?;
    let mut arrivals = wait_for_folders(&a.detections, last.map_or(0, |l| l + 1), a.idle, &stop)?;
    let timeout = Duration::from_secs_f64(a.camera_timeout);
    let (mut lags, mut written, mut steps) = (Vec::new(), 0usize, 0usize);
    let mut last_news = Instant::now();
    let mut unreadable_since: Option<Instant> = None;
    loop {
        let now = Instant::now();
        if arrivals.poll(now) {
            last_news = now;
        }
        let mut ready = arrivals.ready(now, timeout);
        // Idle ends the run only once every file seen is whole (--idle 0 with files present
        // reads them); at the end every frame that has arrived is final, cameras missing or not.
        let idle = last_news.elapsed().as_secs_f64() >= a.idle && !arrivals.unsettled();
        let ended = stop.load(Ordering::SeqCst) || idle || window.reached_until(&ready);
        if ended {
            ready = arrivals.ready(now, Duration::ZERO);
        }
        // A detector that removes old files may remove some before they are written: those
        // frames are said and left out, and the window starts at the earliest file left.
        for (first, last) in posefuse::eval::motion::runs(arrivals.take_lost()) {
            log::warn!("frames {first}..{last}: their files were removed before they were written: left out");
        }
        if let Some(step) = window.plan(&ready, ended, arrivals.earliest.unwrap_or(0)) {
            let step_clock = Instant::now();
            // Notices of the reader and the pipeline are said at the first step, not every step.
            let read = quiet_after_first(steps, || posefuse::input::open(&input, Some((step.from, step.to))));
            // A file seen whole can still be one a detector writes in pieces: read again until
            // it has had --camera-timeout to be finished; then its error ends the run.
            if let Err(e @ (posefuse::Error::Input { .. } | posefuse::Error::Io { .. })) = &read {
                if unreadable_since.get_or_insert(step_clock).elapsed() < timeout {
                    log::debug!("{e}: reading again");
                    std::thread::sleep(Duration::from_millis(50));
                    continue;
                }
            }
            unreadable_since = None;
            let result = quiet_after_first(steps, || read.and_then(|scene| posefuse::reconstruct(&scene, &cfg, engine.as_mut())));
            steps += 1;
            let poses = match result {
                Ok(r) => r.poses,
                Err(posefuse::Error::EmptyScene(_)) => Vec::new(),
                Err(e) => return Err(e.into()),
            };
            log::debug!("step {steps}: frames {}..{} reconstructed in {:.2} s, {} final", step.from, step.to, step_clock.elapsed().as_secs_f64(), step.finals.len());
            for ((f, of_frame), &(_, arrived)) in window.commit(&step, poses).iter().zip(&step.finals) {
                sink.write(*f, of_frame)?;
                lags.push(arrived.elapsed().as_secs_f64());
                written += 1;
            }
            arrivals.drop_before(window.last.map_or(0, |l| l + 1));
        }
        if ended {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    sink.jsonl.sync_all()?;
    lags.sort_by(f64::total_cmp);
    let (median, p99) = (percentile(&lags, 0.5), percentile(&lags, 0.99));
    let last = window.last;
    if a.json {
        println!("{}", serde_json::json!({"written_frames": written, "last_frame": last, "steps": steps, "latency_frames": latency, "lag_s": {"median": median, "p99": p99}, "out": path}));
    } else {
        println!("posefuse live: {written} frames written to {} in {steps} steps (last frame {}), latency {latency} frames", path.display(), last.map_or("none".into(), |l| l.to_string()));
        println!("  lag from a frame's last file to its poses line: median {:.3} s, p99 {:.3} s", median, p99);
    }
    Ok(())
}

/// `f` with only errors logged, after the first step.
fn quiet_after_first<T>(steps: usize, f: impl FnOnce() -> T) -> T {
    let level = log::max_level();
    if steps > 0 {
        log::set_max_level(log::LevelFilter::Error);
    }
    let out = f();
    log::set_max_level(level);
    out
}

/// The detector may not have made its folders yet: they are waited for as files are, up to
/// `idle` seconds.
fn wait_for_folders(dir: &std::path::Path, start: usize, idle: f64, stop: &AtomicBool) -> Result<Arrivals> {
    let (waiting, mut said) = (Instant::now(), false);
    loop {
        match Arrivals::new(dir, start) {
            Ok(r) => return Ok(r),
            Err(e) if stop.load(Ordering::SeqCst) => return Err(e.into()),
            Err(e) if waiting.elapsed().as_secs_f64() >= idle => {
                return Err(anyhow::Error::from(e).context(format!("no camera folder appeared in {idle} s (--idle)")));
            }
            Err(e) => {
                if !std::mem::replace(&mut said, true) {
                    log::info!("{e}: waiting for the detector's folders (up to --idle {idle} s)");
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

/// Where final frames are appended: poses.jsonl, and poses.csv with `--csv`.
struct Sink {
    jsonl: std::fs::File,
    csv: Option<std::fs::File>,
}

impl Sink {
    fn write(&mut self, f: usize, poses: &[PoseFrame]) -> Result<()> {
        let of_frame: Vec<&PoseFrame> = poses.iter().collect();
        writeln!(self.jsonl, "{}", posefuse::output::poses_json::frame_line(f, &of_frame))?;
        self.jsonl.flush()?;
        if let Some(csv) = self.csv.as_mut() {
            for p in poses {
                csv.write_all(posefuse::output::export::csv_row(p.person, p.frame, Some(&p.joints), None).as_bytes())?;
            }
            csv.flush()?;
        }
        Ok(())
    }
}
