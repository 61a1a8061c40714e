//! `poses.json`: the reconstruction and the options that shaped it, nothing else (no timings,
//! dates or backend), so equal results are equal bytes. One line per frame.
//!
//! ```text
//! {"format": "posefuse.poses/1", "units": "m", "joint_names": [...14],
//!  "options": {...}, "people": [0, 1, ...],
//!  "frames": [{"frame": 0, "people": [{"id": 0, "joints": [[x, y, z, confidence] x 14],
//!                                       "views": [cameras that saw the joint x 14]}]}, ...]}
//! ```
//! Confidence (belief mass within 5 cm of the chosen point, scaled down for joints fewer than
//! two cameras saw) is rounded to 3 decimals: engines may differ in the last bits of a float,
//! not in what a user reads. A gap (a joint below `--min-confidence`) has null coordinates.

use crate::model::body::{JOINT_NAMES, NUM_JOINTS};
use crate::error::{Error, Result};
use crate::config::Config;
use crate::poses::PoseFrame;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT: &str = "posefuse.poses/1";

/// A joint's position is `null` where it is a gap (`export::with_gaps`).
#[derive(Serialize, Deserialize)]
struct PersonOut {
    id: usize,
    joints: Vec<(Option<f32>, Option<f32>, Option<f32>, f64)>,
    /// Cameras that saw each joint (absent in files of earlier versions: read as 0).
    #[serde(default)]
    views: Vec<u8>,
}

#[derive(Serialize, Deserialize)]
struct FrameOut {
    frame: usize,
    people: Vec<PersonOut>,
}

#[derive(Deserialize)]
struct FileIn {
    format: String,
    frames: Vec<FrameOut>,
}

fn round3(x: f32) -> f64 {
    (x as f64 * 1000.0).round() / 1000.0
}

fn person_out(p: &PoseFrame) -> PersonOut {
    let at = |x: f32| x.is_finite().then_some(x);
    let joints = p.joints.iter().map(|j| (at(j[0]), at(j[1]), at(j[2]), round3(j[3]))).collect();
    PersonOut { id: p.person, joints, views: p.views.to_vec() }
}

/// A person of a frame line back as a pose; what is wrong with it otherwise.
fn pose_of(frame: usize, p: PersonOut) -> std::result::Result<PoseFrame, String> {
    if p.joints.len() != NUM_JOINTS || !(p.views.is_empty() || p.views.len() == NUM_JOINTS) {
        return Err(format!("frame {frame}, person {}: {} joints and {} view counts, expected {NUM_JOINTS}", p.id, p.joints.len(), p.views.len()));
    }
    let or_gap = |x: Option<f32>| x.unwrap_or(f32::NAN);
    Ok(PoseFrame {
        person: p.id,
        frame,
        joints: std::array::from_fn(|j| {
            let (x, y, z, c) = p.joints[j];
            [or_gap(x), or_gap(y), or_gap(z), c as f32]
        }),
        views: std::array::from_fn(|j| p.views.get(j).copied().unwrap_or(0)),
    })
}

/// One frame as a line of poses.json's `frames` list, without the comma: what `live`
/// appends to `poses.jsonl` (`poses` are that frame's, any order).
pub fn frame_line(frame: usize, poses: &[&PoseFrame]) -> String {
    let mut people: Vec<&&PoseFrame> = poses.iter().collect();
    people.sort_by_key(|p| p.person);
    serde_json::to_string(&FrameOut { frame, people: people.into_iter().map(|p| person_out(p)).collect() }).expect("a frame serialises")
}

/// A `frame_line` back: its frame and poses.
pub fn parse_frame_line(line: &str) -> std::result::Result<(usize, Vec<PoseFrame>), String> {
    let f: FrameOut = serde_json::from_str(line).map_err(|e| format!("not a frame line: {e}"))?;
    let frame = f.frame;
    Ok((frame, f.people.into_iter().map(|p| pose_of(frame, p)).collect::<std::result::Result<_, _>>()?))
}

pub fn to_string(poses: &[PoseFrame], cfg: &Config) -> String {
    let mut people: Vec<usize> = poses.iter().map(|p| p.person).collect();
    people.sort();
    people.dedup();
    let mut frames: Vec<FrameOut> = Vec::new();
    let mut sorted: Vec<&PoseFrame> = poses.iter().collect();
    sorted.sort_by_key(|p| (p.frame, p.person));
    for p in sorted {
        if frames.last().is_none_or(|f| f.frame != p.frame) {
            frames.push(FrameOut { frame: p.frame, people: Vec::new() });
        }
        frames.last_mut().unwrap().people.push(person_out(p));
    }
    let mut s = String::new();
    s.push_str(&format!("{{\"format\": \"{FORMAT}\", \"units\": \"m\",\n"));
    s.push_str(&format!(" \"joint_names\": {},\n", serde_json::to_string(&JOINT_NAMES).unwrap()));
    s.push_str(&format!(" \"options\": {},\n", serde_json::to_string(cfg).unwrap()));
    s.push_str(&format!(" \"people\": {},\n", serde_json::to_string(&people).unwrap()));
    s.push_str(" \"frames\": [");
    for (i, f) in frames.iter().enumerate() {
        s.push_str(if i == 0 { "\n  " } else { ",\n  " });
        s.push_str(&serde_json::to_string(f).unwrap());
    }
    s.push_str("\n ]}\n");
    s
}

/// Positions print as the shortest digits that give back the same f32.
pub fn write(path: &Path, poses: &[PoseFrame], cfg: &Config) -> Result<()> {
    super::write_file(path, to_string(poses, cfg).as_bytes())
}

/// Read poses back (for evaluation of a saved result, and round-trip tests).
pub fn read(path: &Path) -> Result<Vec<PoseFrame>> {
    let file: FileIn = crate::input::read_json(path)?;
    if file.format != FORMAT {
        return Err(Error::input(path.display(), format!("format is \"{}\", expected \"{FORMAT}\"", file.format)));
    }
    let mut out = Vec::new();
    for f in file.frames {
        for p in f.people {
            out.push(pose_of(f.frame, p).map_err(|e| Error::input(path.display(), e))?);
        }
    }
    Ok(out)
}
