//! `posefuse detect`: only the 2D stage. Runs the pose network on every camera's video (or
//! image folder) and writes what `reconstruct --detections` reads: one `<camera>_json` folder
//! of OpenPose JSON files (COCO-17 keypoints, one file per frame) per camera, and
//! `video_info.json` with each camera's size and frame rate. The files are written together at
//! the end: a run that fails leaves the folder as it was.

use anyhow::Result;
use clap::Args;
use posefuse::detect::{DEFAULT_INPUT_SIZE, DetectOptions};
use posefuse::output::outputs::{InputPaths, Outputs};
use std::path::PathBuf;

#[derive(Args)]
pub struct DetectArgs {
    /// One video per camera (.mp4, .avi, .mov, .mkv, .webm, ...), or one folder of numbered
    /// images per camera, named after the calibration's cameras.
    #[arg(long)]
    videos: PathBuf,
    /// Where the keypoint folders go.
    #[arg(long, default_value = "posefuse-detect")]
    out_dir: PathBuf,
    /// The pose network as ONNX, MoveNet MultiPose Lightning or tf-pose mobilenet-thin, recognised
    /// from the file (default: POSEFUSE_MODEL, else MoveNet from ../shared/models).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The network input's long side, pixels (a multiple of 32).
    #[arg(long, default_value_t = DEFAULT_INPUT_SIZE)]
    input_size: usize,
    /// Frames A..B (inclusive) of the recordings.
    #[arg(long, value_parser = super::parse_range)]
    frames_range: Option<(usize, usize)>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(a: DetectArgs) -> Result<()> {
    if let Some(t) = a.threads {
        super::set_threads(t)?;
    }
    let opts = DetectOptions { model: a.model.clone(), input_size: a.input_size, frames: a.frames_range };
    let mut outputs = Outputs::new(&InputPaths { files: Vec::new(), folders: vec![a.videos.clone()] });
    outputs.own(&a.out_dir)?;
    let plan = posefuse::detect::plan(&a.videos, &opts)?;
    let folders: Vec<PathBuf> = plan.recordings.iter().map(|r| a.out_dir.join(format!("{}_json", r.camera))).collect();
    for f in &folders {
        outputs.own(f)?;
    }
    let total = plan.last.map(|l| (l + 1 - plan.first) as u64 * plan.recordings.len() as u64);
    let bar = super::progress_bar(false, total.unwrap_or(0), super::NETWORK_BAR);
    let started = std::time::Instant::now();
    let frames = posefuse::detect::run(
        &plan,
        &mut |f, seen| {
            for ((r, dir), s) in plan.recordings.iter().zip(&folders).zip(&seen) {
                outputs.stage(&dir.join(format!("{}_{f:012}_keypoints.json", r.camera)), posefuse::detect::openpose_json(s).as_bytes())?;
            }
            Ok(())
        },
        &|n| bar.set_position(n),
    )?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let info: serde_json::Map<String, serde_json::Value> = plan
        .recordings
        .iter()
        .map(|r| (r.camera.clone(), serde_json::json!({"width": r.width, "height": r.height, "fps": r.fps, "frames_decoded": frames, "source": r.path})))
        .collect();
    outputs.stage(&a.out_dir.join("video_info.json"), serde_json::to_string_pretty(&info)?.as_bytes())?;
    outputs.commit()?;
    let camera_frames = frames * plan.recordings.len();
    println!(
        "posefuse detect: {} cameras x {frames} frames ({}..{}) in {seconds:.1} s ({:.1} camera-frames/s), {} at {}x{} per camera; written to {}",
        plan.recordings.len(),
        plan.first,
        plan.first + frames.saturating_sub(1),
        camera_frames as f64 / seconds,
        plan.model.display(),
        plan.networks[0].letterbox.input.0,
        plan.networks[0].letterbox.input.1,
        a.out_dir.display()
    );
    Ok(())
}
