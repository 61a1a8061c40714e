//! A scene: calibrated cameras, per-camera 2D evidence (heat maps and detected 2D people) over
//! a range of frames, and optionally the 3D ground truth.

use crate::model::body::NUM_JOINTS;
use crate::model::camera::Camera;
use crate::error::Error;
use crate::model::heatmap::{HeatMaps, MapLayout};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Frame numbers at or above this are refused: no recording has that many frames (a day at 1000
/// fps is 8.6e7), and a number near the integer limit would wrap.
const MAX_FRAME_NUMBER: usize = 1 << 40;

/// One detected 2D person: per joint (x px, y px, score); score 0 means not detected.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection2D {
    pub joints: [[f32; 3]; NUM_JOINTS],
}

impl Detection2D {
    /// Bounding box (xmin, ymin, xmax, ymax) of the detected joints.
    pub fn bbox(&self) -> Option<[f32; 4]> {
        let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        let mut any = false;
        for j in self.joints.iter().filter(|j| j[2] > 0.0) {
            any = true;
            b = [b[0].min(j[0]), b[1].min(j[1]), b[2].max(j[0]), b[3].max(j[1])];
        }
        any.then_some(b)
    }
}

/// Ground-truth 3D poses, metres, in the same layout as Shelf's `shelf_gt3d_dev.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub frames: Vec<GtFrame>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtFrame {
    pub frame: usize,
    pub actors: Vec<GtActor>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtActor {
    pub id: usize,
    pub joints_m: [[f64; 3]; NUM_JOINTS],
}

/// Keypoint evidence, rendered into heat maps on demand (a chunk of frames at a time), so that a
/// long clip of keypoints never holds all its maps in memory. `peaks[frame][camera][joint]`
/// lists every detected peak of that joint type (every person's) as (x px, y px, score).
#[derive(Clone, Debug)]
pub struct Peaks {
    pub sigma_px: f32,
    pub peaks: Vec<Vec<Vec<Vec<[f32; 3]>>>>,
}

/// Heat maps kept in files and decoded on demand (OpenPose's PNGs: `input::openpose_heatmaps`).
pub trait MapFiles: Send + Sync + std::fmt::Debug {
    /// The maps of frames [start, start + n) of the files (relative to their first frame),
    /// laid out as `layouts`, labelled as starting at absolute frame `first_frame + start`.
    fn chunk(&self, first_frame: usize, start: usize, n: usize, layouts: &[MapLayout]) -> Result<HeatMaps, Error>;
    /// Frames [start, start + n) as files of their own.
    fn select(&self, start: usize, n: usize) -> Arc<dyn MapFiles>;
}

/// Where a scene's heat maps come from.
#[derive(Clone, Debug)]
pub enum Evidence {
    /// Dense maps of every frame, in memory (scene folders, the built-in scene).
    Maps(HeatMaps),
    /// Keypoints, rendered as Gaussians a chunk of frames at a time.
    Keypoints(Peaks),
    /// Files decoded a chunk of frames at a time.
    Files(Arc<dyn MapFiles>),
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    pub cameras: Vec<Camera>,
    pub fps: f32,
    /// Absolute number of the scene's first frame, and how many frames it holds.
    pub first_frame: usize,
    pub frames: usize,
    /// Each camera's heat-map resolution.
    pub layouts: Vec<MapLayout>,
    pub evidence: Evidence,
    /// `detections[camera][frame - first_frame]`: the 2D people found there.
    pub detections: Vec<Vec<Vec<Detection2D>>>,
    pub gt: Option<GroundTruth>,
}

impl Scene {
    /// The dense maps, when the evidence is held in memory.
    pub fn maps(&self) -> Option<&HeatMaps> {
        match &self.evidence {
            Evidence::Maps(h) => Some(h),
            _ => None,
        }
    }

    pub fn maps_mut(&mut self) -> Option<&mut HeatMaps> {
        match &mut self.evidence {
            Evidence::Maps(h) => Some(h),
            _ => None,
        }
    }

    /// Floats of heat maps per frame (every camera and joint).
    pub fn frame_stride(&self) -> usize {
        HeatMaps::frame_offsets(&self.layouts, NUM_JOINTS).1
    }

    /// Heat maps of frames [start, start + n) (relative to the first frame).
    pub fn heat_chunk(&self, start: usize, n: usize) -> Result<HeatMaps, Error> {
        match &self.evidence {
            Evidence::Maps(h) => Ok(h.slice_frames(start, n)),
            Evidence::Files(files) => files.chunk(self.first_frame, start, n, &self.layouts),
            Evidence::Keypoints(p) => {
                let mut h = HeatMaps::zeros(self.first_frame + start, n, NUM_JOINTS, self.layouts.clone());
                for f in 0..n {
                    for (c, per_cam) in p.peaks[start + f].iter().enumerate() {
                        for (j, list) in per_cam.iter().enumerate() {
                            for k in list {
                                h.splat(f, c, j, [k[0], k[1]], k[2], p.sigma_px);
                            }
                        }
                    }
                }
                Ok(h)
            }
        }
    }

    /// Check the parts against each other and each camera (`Camera::problem`, `rig_problem`); `source` names where the scene came from, for the
    /// message.
    pub fn validate(&self, source: &str) -> Result<(), Error> {
        let bad = |msg: String| Err(Error::input(source, msg));
        if self.cameras.is_empty() {
            return bad("the scene has no cameras".into());
        }
        if self.frames == 0 {
            return bad("the scene has no frames".into());
        }
        if self.first_frame.checked_add(self.frames).is_none_or(|end| end > MAX_FRAME_NUMBER) {
            return bad(format!("frames {} + {}: frame numbers must stay below {MAX_FRAME_NUMBER}", self.first_frame, self.frames));
        }
        for c in &self.cameras {
            if let Some(problem) = c.problem() {
                return bad(format!("camera {}: {problem}", c.name));
            }
        }
        if let Some(problem) = crate::model::camera::rig_problem(&self.cameras) {
            return bad(problem);
        }
        if self.layouts.len() != self.cameras.len() {
            return bad(format!("the calibration has {} cameras but the heat maps have {}", self.cameras.len(), self.layouts.len()));
        }
        if self.detections.len() != self.cameras.len() {
            return bad(format!("the calibration has {} cameras but the detections have {}", self.cameras.len(), self.detections.len()));
        }
        for (c, per_cam) in self.detections.iter().enumerate() {
            if per_cam.len() != self.frames {
                return bad(format!("camera {c} ({}) has detections for {} frames, the scene {}", self.cameras[c].name, per_cam.len(), self.frames));
            }
            for (f, people) in per_cam.iter().enumerate() {
                for (k, d) in people.iter().enumerate() {
                    if d.joints.iter().flatten().any(|v| !v.is_finite()) {
                        return bad(format!(
                            "frame {}, camera {c} ({}), person {k}: a detection holds a non-finite value",
                            self.first_frame + f,
                            self.cameras[c].name
                        ));
                    }
                }
            }
        }
        match &self.evidence {
            Evidence::Keypoints(p) => {
                if p.peaks.len() != self.frames {
                    return bad(format!("keypoints for {} frames, expected {}", p.peaks.len(), self.frames));
                }
                for (f, per_frame) in p.peaks.iter().enumerate() {
                    if per_frame.len() != self.cameras.len() {
                        return bad(format!("frame {}: keypoints for {} cameras, the calibration has {}", self.first_frame + f, per_frame.len(), self.cameras.len()));
                    }
                    for (c, per_cam) in per_frame.iter().enumerate() {
                        for (j, list) in per_cam.iter().enumerate() {
                            if let Some(k) = list.iter().find(|k| !k.iter().all(|v| v.is_finite()) || !(0.0..=1.0).contains(&k[2])) {
                                return bad(format!(
                                    "frame {}, camera {c} ({}), joint {j}: keypoint {k:?} is not finite or its score is outside [0, 1]",
                                    self.first_frame + f,
                                    self.cameras[c].name
                                ));
                            }
                        }
                    }
                }
            }
            Evidence::Maps(h) => {
                if h.layouts != self.layouts || h.frames != self.frames || h.first_frame != self.first_frame {
                    return bad(format!(
                        "heat maps of frames {}..{} in {} layouts, but the scene has frames {}..{} in {}",
                        h.first_frame,
                        h.first_frame + h.frames,
                        h.layouts.len(),
                        self.first_frame,
                        self.first_frame + self.frames,
                        self.layouts.len()
                    ));
                }
                if let Some((f, c, j, v)) = h.find_invalid() {
                    return bad(format!(
                        "frame {f}, camera {c} ({}), joint {} ({}): heat-map value {v} is not a finite number in [0, 1]",
                        self.cameras[c].name,
                        j,
                        crate::model::body::JOINT_NAMES.get(j).unwrap_or(&"?")
                    ));
                }
            }
            Evidence::Files(_) => {}
        }
        Ok(())
    }

    /// The frames `first..=last` (absolute numbers) as a scene of their own.
    pub fn select_frames(&self, first: usize, last: usize) -> Result<Scene, Error> {
        let (a, b) = (self.first_frame, self.first_frame + self.frames - 1);
        if first > last {
            return Err(Error::input(&self.name, format!("frames {first}..{last}: the first is after the last")));
        }
        if first < a || last > b {
            return Err(Error::input(&self.name, format!("frames {first}..{last} are outside the data, which holds frames {a}..{b}")));
        }
        let (s, n) = (first - a, last - first + 1);
        let gt = self.gt.as_ref().map(|g| GroundTruth { frames: g.frames.iter().filter(|f| f.frame >= first && f.frame <= last).cloned().collect() });
        let evidence = match &self.evidence {
            Evidence::Maps(h) => Evidence::Maps(h.slice_frames(s, n)),
            Evidence::Keypoints(p) => Evidence::Keypoints(Peaks { sigma_px: p.sigma_px, peaks: p.peaks[s..s + n].to_vec() }),
            Evidence::Files(f) => Evidence::Files(f.select(s, n)),
        };
        Ok(Scene {
            name: self.name.clone(),
            cameras: self.cameras.clone(),
            fps: self.fps,
            first_frame: first,
            frames: n,
            layouts: self.layouts.clone(),
            evidence,
            detections: self.detections.iter().map(|d| d[s..s + n].to_vec()).collect(),
            gt,
        })
    }
}
