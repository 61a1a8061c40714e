//! The 2D stage: a pose network run on every camera's frames (`posefuse detect`). The
//! recordings are decoded a frame at a time (`video`), scaled into the network's input
//! (`letterbox`), and the network's people (`network`) come back in image pixels, frame by
//! frame for all cameras together, so memory stays bounded on long recordings.

pub mod letterbox;
pub mod movenet;
pub mod network;
pub mod tfpose;
pub mod video;

use crate::error::{Error, Result};
use letterbox::Letterbox;
use network::{Candidates, Network, Person2D};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use video::{Frames, Recording};

/// What `detect` runs.
#[derive(Clone, Debug)]
pub struct DetectOptions {
    /// The network's ONNX file (`network::find_model`).
    pub model: Option<PathBuf>,
    /// The network input's long side, pixels (a multiple of 32).
    pub input_size: usize,
    /// Frames A..B (inclusive) of the recordings; `None`: all.
    pub frames: Option<(usize, usize)>,
}

/// MoveNet was trained near 256 pixels; at 448 on the long side of a portrait HD frame the
/// short side is 256 (at 512 x 896 it invents people).
pub const DEFAULT_INPUT_SIZE: usize = 448;

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions { model: None, input_size: DEFAULT_INPUT_SIZE, frames: None }
    }
}

/// Frames decoded and run per camera before their people are handed on: memory stays this many
/// frames per camera.
const BATCH: usize = 16;

/// The recordings of `dir` and the network that will run on them, checked before any frame is
/// decoded: each camera's letterbox comes from its own image size.
pub struct Plan {
    pub recordings: Vec<Recording>,
    pub networks: Vec<Network>,
    pub model: PathBuf,
    pub first: usize,
    /// The last frame to run (inclusive), where a range or the recordings bound it.
    pub last: Option<usize>,
}

pub fn plan(dir: &Path, opts: &DetectOptions) -> Result<Plan> {
    let recordings = video::recordings(dir)?;
    let model = network::find_model(opts.model.as_deref())?;
    if !model.is_file() {
        return Err(Error::input(model.display(), format!("no such model file: {}", network::WHERE_MODELS_COME_FROM)));
    }
    let letterboxes: Vec<Letterbox> = recordings.iter().map(|r| Letterbox::new((r.width, r.height), opts.input_size)).collect::<Result<_>>()?;
    let networks = Network::load(&model, &letterboxes)?;
    let known: Vec<usize> = recordings.iter().filter_map(|r| r.frames).collect();
    let shortest = known.iter().min().map(|&n| n.saturating_sub(1));
    let (first, last) = match opts.frames {
        Some((a, b)) => {
            if let Some(s) = shortest.filter(|&s| a > s) {
                return Err(Error::input(dir.display(), format!("--frames-range {a}..{b} starts after the recordings' last frame {s}")));
            }
            (a, Some(shortest.map_or(b, |s| s.min(b))))
        }
        None => (0, shortest),
    };
    Ok(Plan { recordings, networks, model, first, last })
}

/// What the network found in one camera's frame.
#[derive(Clone, Debug)]
pub struct Seen {
    pub people: Vec<Person2D>,
    /// The peaks of its keypoint heat maps.
    pub candidates: Candidates,
}

/// Runs `plan`: `each(frame, what each camera saw)` in frame order, on the calling thread;
/// `progress(camera-frames done)` as it goes. Stops at the end of the shortest recording (said,
/// with every camera's length, where they differ). Returns the frames run.
pub fn run(plan: &Plan, each: &mut dyn FnMut(usize, Vec<Seen>) -> Result<()>, progress: &(dyn Fn(u64) + Sync)) -> Result<usize> {
    let mut streams: Vec<Frames> = plan.recordings.iter().zip(&plan.networks).map(|(r, n)| r.frames(n.letterbox, plan.first)).collect::<Result<_>>()?;
    let done = std::sync::atomic::AtomicU64::new(0);
    let mut frame = plan.first;
    loop {
        let want = plan.last.map_or(BATCH, |l| (l + 1).saturating_sub(frame).min(BATCH));
        if want == 0 {
            break;
        }
        // Each camera's frames decoded in order (the cameras in parallel), then the network on
        // every camera-frame of the batch at once: with 3 or 5 cameras on 2 cores, one task per
        // camera left a core idle for a third or a fifth of each batch.
        let inputs: Vec<Vec<Vec<u8>>> = streams
            .par_iter_mut()
            .map(|s| {
                let mut out = Vec::with_capacity(want);
                while out.len() < want {
                    let Some(input) = s.next_frame()? else { break };
                    out.push(input);
                }
                Ok(out)
            })
            .collect::<Result<_>>()?;
        let batches: Vec<Vec<Seen>> = inputs
            .par_iter()
            .zip(plan.networks.par_iter())
            .map(|(frames, net)| {
                frames
                    .par_iter()
                    .map(|input| {
                        let (people, candidates) = net.run(input)?;
                        progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                        Ok(Seen { people, candidates })
                    })
                    .collect::<Result<Vec<Seen>>>()
            })
            .collect::<Result<_>>()?;
        let n = batches.iter().map(Vec::len).min().unwrap_or(0);
        let mut per_camera: Vec<std::vec::IntoIter<Seen>> = batches.into_iter().map(|b| b.into_iter()).collect();
        for k in 0..n {
            each(frame + k, per_camera.iter_mut().map(|c| c.next().expect("n frames from every camera")).collect())?;
        }
        frame += n;
        if n < want {
            say_lengths(plan, &per_camera.iter().map(|c| c.len()).collect::<Vec<_>>(), frame);
            break;
        }
    }
    Ok(frame - plan.first)
}

/// Where some cameras had frames beyond the last common one, they are said with their lengths.
fn say_lengths(plan: &Plan, extra: &[usize], end: usize) {
    if extra.iter().all(|&e| e == 0) && plan.recordings.iter().all(|r| r.frames.is_none_or(|n| n <= end)) {
        return;
    }
    let lengths: Vec<String> = plan.recordings.iter().map(|r| format!("{} {}", r.camera, r.frames.map_or("?".into(), |n| n.to_string()))).collect();
    log::warn!("the cameras' recordings differ in length (frames: {}): frames {}..{} are the ones all have, and were used", lengths.join(", "), plan.first, end.saturating_sub(1));
}

/// One frame's people as OpenPose JSON with COCO-17 keypoints, and its heat maps' peaks as
/// OpenPose's `--part_candidates`, as `--detections` reads them: positions to 0.01 px, scores
/// to 1e-4.
pub fn openpose_json(seen: &Seen) -> String {
    let triple = |k: &[f32; 3]| [round(k[0], POSITION), round(k[1], POSITION), round(k[2], SCORE)];
    let people: Vec<serde_json::Value> = seen
        .people
        .iter()
        .map(|p| {
            let kp: Vec<f64> = p.keypoints.iter().flat_map(triple).collect();
            serde_json::json!({"person_id": [-1], "pose_keypoints_2d": kp, "person_score": round(p.score, SCORE)})
        })
        .collect();
    let parts: serde_json::Map<String, serde_json::Value> = seen.candidates.iter().enumerate().map(|(k, list)| (k.to_string(), list.iter().flat_map(triple).collect::<Vec<f64>>().into())).collect();
    serde_json::json!({"version": 1.3, "people": people, "part_candidates": [parts]}).to_string()
}

/// `seen` with the numbers `openpose_json` writes, as `--detections` reads them back: the
/// videos' run in memory gives what `detect` and `--detections` give.
pub fn rounded(mut seen: Seen) -> Seen {
    let r = |k: &mut [f32; 3]| *k = [round(k[0], POSITION) as f32, round(k[1], POSITION) as f32, round(k[2], SCORE) as f32];
    for p in &mut seen.people {
        p.keypoints.iter_mut().for_each(r);
        p.score = round(p.score, SCORE) as f32;
    }
    seen.candidates.iter_mut().flatten().for_each(r);
    seen
}

const POSITION: f64 = 100.0;
const SCORE: f64 = 10000.0;

fn round(v: f32, by: f64) -> f64 {
    (v as f64 * by).round() / by
}
