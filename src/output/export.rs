//! Exports of a reconstruction for the tools users take it to next (`--export`, any of):
//!
//! - `json`: `poses.json` (src/output/poses_json.rs), world coordinates as the calibration has them.
//! - `csv`: `poses.csv`, Anipose's columns: `<joint>_x, <joint>_y, <joint>_z, <joint>_error,
//!   <joint>_ncams, <joint>_score` for the 14 joints, then `person`, `frame` and `fnum` (Anipose's
//!   name for the frame). Metres, world frame; `_error` is the joint's mean reprojection error
//!   (px) over the `_ncams` views that detected it, `_score` its confidence. Anipose's own
//!   tools find the body parts by their `_error` columns (`scripts/check_exports.py` reads the
//!   file with them). One row per person and frame from the person's first to last frame; a
//!   frame in between where the person was not reconstructed is a row of `NaN` (what pandas
//!   and Anipose take as missing). Without the 2D evidence at hand, `_error` and `_ncams` are
//!   `NaN`.
//! - `trc`: `person_<id>.trc`, OpenSim's marker format (PathFileType 4), one per person: 14
//!   markers named like the joints, metres, y up (`up::Up::to_y_up`: for a z-up world X = x,
//!   Y = z, Z = -y). Frames from the person's first to last; gaps are `NaN` markers, which
//!   OpenSim treats as missing.
//! - `c3d`: `person_<id>.c3d` (src/output/c3d.rs), the same markers and frame, gaps as invalid
//!   markers.
//! - `bvh`: `person_<id>.bvh` (src/output/bvh.rs), a skeleton with the person's bone lengths and
//!   rotations per frame, y up.
//! - `html`: `viewer.html` (src/output/viewer.rs), a page that plays the reconstruction.

use crate::model::body::{JOINT_NAMES, NUM_JOINTS};
use crate::model::camera::Camera;
use crate::error::{Error, Result};
use crate::poses::PoseFrame;
use crate::output::up::Up;
use glam::DMat3;
use super::outputs::Outputs;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// Which files `write_all` writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Exports {
    pub json: bool,
    pub csv: bool,
    pub trc: bool,
    pub c3d: bool,
    pub bvh: bool,
    pub html: bool,
}

impl Exports {
    /// Does any chosen export need the world's up (the y-up ones)?
    pub fn need_up(&self) -> bool {
        self.trc || self.c3d || self.bvh || self.html
    }
}

/// The names `--export` takes, in the order the docs list them.
pub const NAMES: &str = "json, csv, trc, c3d, bvh, html";

impl std::str::FromStr for Exports {
    type Err = String;
    fn from_str(s: &str) -> Result<Exports, String> {
        let mut e = Exports::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part {
                "json" => e.json = true,
                "csv" => e.csv = true,
                "trc" => e.trc = true,
                "c3d" => e.c3d = true,
                "bvh" => e.bvh = true,
                "html" => e.html = true,
                other => return Err(format!("unknown export {other:?}: choose from {NAMES}")),
            }
        }
        if e == Exports::default() {
            return Err(format!("--export needs at least one of {NAMES}"));
        }
        Ok(e)
    }
}

/// `poses` with every joint whose confidence is below `min_confidence` made a gap: its position
/// NaN (null in JSON, NaN in CSV and TRC), its confidence kept.
pub fn with_gaps(poses: &[PoseFrame], min_confidence: f32) -> Vec<PoseFrame> {
    poses
        .iter()
        .map(|p| {
            let mut q = p.clone();
            for j in q.joints.iter_mut().filter(|j| j[3] < min_confidence) {
                j[..3].fill(f32::NAN);
            }
            q
        })
        .collect()
}

/// Per person: frame -> joints, in frame order.
fn by_person(poses: &[PoseFrame]) -> BTreeMap<usize, BTreeMap<usize, [[f32; 4]; NUM_JOINTS]>> {
    let mut m: BTreeMap<usize, BTreeMap<usize, [[f32; 4]; NUM_JOINTS]>> = BTreeMap::new();
    for p in poses {
        m.entry(p.person).or_default().insert(p.frame, p.joints);
    }
    m
}

/// Per pose (in the order of `poses`) and joint: reprojection error (px) and views, as
/// `motion::joint_evidence` gives them.
pub type Evidence = [(f32, u32); NUM_JOINTS];

/// The CSV's header line (with its newline).
pub fn csv_header() -> String {
    let mut s = String::new();
    for name in JOINT_NAMES {
        let _ = write!(s, "{name}_x,{name}_y,{name}_z,{name}_error,{name}_ncams,{name}_score,");
    }
    s.push_str("person,frame,fnum\n");
    s
}

/// One CSV row (with its newline): `joints` None is a gap row of `NaN`.
pub fn csv_row(person: usize, frame: usize, joints: Option<&[[f32; 4]; NUM_JOINTS]>, evidence: Option<&Evidence>) -> String {
    let mut s = String::new();
    match joints {
        Some(j) => {
            for (k, v) in j.iter().enumerate() {
                let (err, n) = match evidence {
                    Some(e) if e[k].1 > 0 => (format!("{:.2}", e[k].0), e[k].1.to_string()),
                    Some(_) => ("NaN".to_string(), "0".to_string()),
                    None => ("NaN".to_string(), "NaN".to_string()),
                };
                let _ = write!(s, "{},{},{},{err},{n},{},", v[0], v[1], v[2], (v[3] as f64 * 1000.0).round() / 1000.0);
            }
        }
        None => s.push_str(&"NaN,".repeat(6 * NUM_JOINTS)),
    }
    let _ = writeln!(s, "{person},{frame},{frame}");
    s
}

pub fn csv(poses: &[PoseFrame], evidence: Option<&[Evidence]>) -> String {
    let mut s = csv_header();
    let mut at: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for (i, p) in poses.iter().enumerate() {
        at.insert((p.person, p.frame), i);
    }
    for (person, frames) in by_person(poses) {
        let (first, last) = (*frames.keys().next().unwrap(), *frames.keys().last().unwrap());
        for f in first..=last {
            let ev = evidence.and_then(|e| at.get(&(person, f)).map(|&i| &e[i]));
            s.push_str(&csv_row(person, f, frames.get(&f), ev));
        }
    }
    s
}

/// A person's frames with the joints in the y-up frame `m` (`Up::to_y_up`).
fn y_up(frames: &BTreeMap<usize, [[f32; 4]; NUM_JOINTS]>, up: &Up, m: &DMat3) -> BTreeMap<usize, [[f32; 4]; NUM_JOINTS]> {
    frames.iter().map(|(&f, j)| (f, j.map(|v| {
        let p = up.y_up(m, [v[0], v[1], v[2]]);
        [p[0], p[1], p[2], v[3]]
    }))).collect()
}

/// The TRC file of one person, joints already y up; frames numbered from 1 at the person's
/// first frame.
pub fn trc(name: &str, frames: &BTreeMap<usize, [[f32; 4]; NUM_JOINTS]>, fps: f32) -> String {
    let (first, last) = (*frames.keys().next().unwrap(), *frames.keys().last().unwrap());
    let n = last - first + 1;
    let mut s = String::new();
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\t{name}");
    let _ = writeln!(s, "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames");
    let _ = writeln!(s, "{fps:.2}\t{fps:.2}\t{n}\t{NUM_JOINTS}\tm\t{fps:.2}\t{}\t{n}", first + 1);
    s.push_str("Frame#\tTime");
    for j in JOINT_NAMES {
        let _ = write!(s, "\t{j}\t\t");
    }
    s.push_str("\n\t");
    for k in 1..=NUM_JOINTS {
        let _ = write!(s, "\tX{k}\tY{k}\tZ{k}");
    }
    s.push_str("\n\n");
    for (i, f) in (first..=last).enumerate() {
        let _ = write!(s, "{}\t{:.6}", i + 1, i as f64 / fps as f64);
        match frames.get(&f) {
            Some(j) => {
                for v in j {
                    let _ = write!(s, "\t{}\t{}\t{}", v[0], v[1], v[2]);
                }
            }
            None => s.push_str(&"\tNaN".repeat(3 * NUM_JOINTS)),
        }
        s.push('\n');
    }
    s
}

/// `dir/poses.json`, or `json_path` where given.
fn json_file(dir: &Path, json_path: Option<&Path>) -> std::path::PathBuf {
    json_path.map(Path::to_path_buf).unwrap_or_else(|| dir.join("poses.json"))
}

/// The paths of the exports whose names do not depend on the poses (poses.json, or
/// `json_path`; poses.csv; viewer.html), where chosen: what a run checks before it starts.
pub fn fixed_paths(dir: &Path, json_path: Option<&Path>, which: Exports) -> Vec<std::path::PathBuf> {
    let json = which.json.then(|| json_file(dir, json_path));
    json.into_iter().chain(which.csv.then(|| dir.join("poses.csv"))).chain(which.html.then(|| dir.join("viewer.html"))).collect()
}

/// What the exports are made of.
pub struct Reconstructed<'a> {
    pub poses: &'a [PoseFrame],
    /// Fills the CSV's `_error` and `_ncams` columns when given (one per pose).
    pub evidence: Option<&'a [Evidence]>,
    pub cfg: &'a crate::Config,
    pub fps: f32,
    /// The world's up (`up::resolve`): TRC, C3D, BVH and the viewer are written y up. Needed
    /// only for them (`Exports::need_up`).
    pub up: Option<&'a Up>,
    /// Drawn by the viewer.
    pub cameras: &'a [Camera],
}

/// Stage the chosen exports into `dir` (`outputs::Outputs`, renamed into place at its
/// commit); `json_path` replaces `dir/poses.json` when given. Joints below
/// `cfg.min_confidence` are written as gaps (`with_gaps`). Returns each BVH's residual
/// (person, how far its joints are from the poses').
pub fn write_all(out: &mut Outputs, dir: &Path, json_path: Option<&Path>, which: Exports, r: &Reconstructed) -> Result<Vec<(usize, super::bvh::Residual)>> {
    let fps = r.fps;
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(Error::Config(format!("the frame rate must be positive for the exports, got {fps}")));
    }
    let gapped;
    let poses = if r.cfg.min_confidence > 0.0 {
        gapped = with_gaps(r.poses, r.cfg.min_confidence);
        &gapped[..]
    } else {
        r.poses
    };
    if which.json {
        out.stage(&json_file(dir, json_path), super::poses_json::to_string(poses, r.cfg).as_bytes())?;
    }
    if which.csv {
        let p = dir.join("poses.csv");
        if let Some(e) = r.evidence.filter(|e| e.len() != poses.len()) {
            return Err(Error::Config(format!("{} evidence rows for {} poses", e.len(), poses.len())));
        }
        out.stage(&p, csv(poses, r.evidence).as_bytes())?;
    }
    let mut residuals = Vec::new();
    if !which.need_up() {
        return Ok(residuals);
    }
    let up = r.up.ok_or_else(|| Error::Config("the y-up exports (trc, c3d, bvh, html) need the world's up".into()))?;
    let m = up.to_y_up();
    if which.trc || which.c3d || which.bvh {
        let views: BTreeMap<(usize, usize), [u8; NUM_JOINTS]> = poses.iter().map(|p| ((p.person, p.frame), p.views)).collect();
        for (person, frames) in by_person(poses) {
            let frames = y_up(&frames, up, &m);
            if which.trc {
                let name = format!("person_{person}.trc");
                out.stage(&dir.join(&name), trc(&name, &frames, fps).as_bytes())?;
            }
            if which.c3d {
                let track: super::c3d::Track = frames.iter().map(|(&f, j)| (f, (*j, views[&(person, f)]))).collect();
                out.stage(&dir.join(format!("person_{person}.c3d")), &super::c3d::write(&format!("person_{person}"), &track, fps)?)?;
            }
            if which.bvh {
                let (text, residual) = super::bvh::write(&frames, fps)?;
                out.stage(&dir.join(format!("person_{person}.bvh")), text.as_bytes())?;
                residuals.push((person, residual));
            }
        }
    }
    if which.html {
        out.stage(&dir.join("viewer.html"), super::viewer::html(poses, r.cameras, fps, up).as_bytes())?;
    }
    Ok(residuals)
}
