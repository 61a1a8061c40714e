//! A scene: calibrated cameras, per-camera 2D evidence (heat maps and detected 2D people) over
//! a range of frames, and optionally the 3D ground truth.

use crate::body::NUM_JOINTS;
use crate::camera::Camera;
use crate::error::Error;
use crate::heatmap::HeatMaps;
use serde::{Deserialize, Serialize};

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

#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    pub cameras: Vec<Camera>,
    pub fps: f32,
    /// Heat maps of every frame; their `first_frame` and `frames` define the scene's frames.
    /// When `peaks` is set, this holds only the layouts and the maps are rendered from it.
    pub heatmaps: HeatMaps,
    pub peaks: Option<Peaks>,
    /// OpenPose heat-map PNGs, decoded a chunk at a time; when set, `heatmaps` holds only
    /// the layouts.
    pub heat_files: Option<crate::io::openpose_heatmaps::HeatmapPngs>,
    /// `detections[camera][frame - first_frame]`: the 2D people found there.
    pub detections: Vec<Vec<Vec<Detection2D>>>,
    pub gt: Option<GroundTruth>,
}

impl Scene {
    pub fn first_frame(&self) -> usize {
        self.heatmaps.first_frame
    }
    pub fn frames(&self) -> usize {
        self.heatmaps.frames
    }

    /// Heat maps of frames [start, start + n) (relative to the first frame).
    pub fn heat_chunk(&self, start: usize, n: usize) -> Result<HeatMaps, Error> {
        if let Some(files) = &self.heat_files {
            return files.chunk(self.first_frame(), start, n);
        }
        let Some(p) = &self.peaks else { return Ok(self.heatmaps.slice_frames(start, n)) };
        let mut h = HeatMaps::zeros(self.first_frame() + start, n, self.heatmaps.joints, self.heatmaps.layouts.clone());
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

    /// Check the parts against each other; `source` names where the scene came from, for the
    /// message.
    pub fn validate(&self, source: &str) -> Result<(), Error> {
        let bad = |msg: String| Err(Error::input(source, msg));
        if self.cameras.is_empty() {
            return bad("the scene has no cameras".into());
        }
        if self.frames() == 0 {
            return bad("the scene has no frames".into());
        }
        if self.heatmaps.cameras() != self.cameras.len() {
            return bad(format!(
                "the calibration has {} cameras but the heat maps have {}",
                self.cameras.len(),
                self.heatmaps.cameras()
            ));
        }
        if self.detections.len() != self.cameras.len() {
            return bad(format!(
                "the calibration has {} cameras but the detections have {}",
                self.cameras.len(),
                self.detections.len()
            ));
        }
        for (c, per_cam) in self.detections.iter().enumerate() {
            if per_cam.len() != self.frames() {
                return bad(format!(
                    "camera {c} ({}) has detections for {} frames, the heat maps for {}",
                    self.cameras[c].name,
                    per_cam.len(),
                    self.frames()
                ));
            }
            for (f, people) in per_cam.iter().enumerate() {
                for (k, d) in people.iter().enumerate() {
                    if d.joints.iter().flatten().any(|v| !v.is_finite()) {
                        return bad(format!(
                            "frame {}, camera {c} ({}), person {k}: a detection holds a non-finite value",
                            self.first_frame() + f,
                            self.cameras[c].name
                        ));
                    }
                }
            }
        }
        if let Some(p) = &self.peaks {
            if p.peaks.len() != self.frames() {
                return bad(format!("keypoints for {} frames, expected {}", p.peaks.len(), self.frames()));
            }
            for (f, per_frame) in p.peaks.iter().enumerate() {
                if per_frame.len() != self.cameras.len() {
                    return bad(format!("frame {}: keypoints for {} cameras, the calibration has {}", self.first_frame() + f, per_frame.len(), self.cameras.len()));
                }
                for (c, per_cam) in per_frame.iter().enumerate() {
                    for (j, list) in per_cam.iter().enumerate() {
                        if let Some(k) = list.iter().find(|k| !k.iter().all(|v| v.is_finite()) || !(0.0..=1.0).contains(&k[2])) {
                            return bad(format!(
                                "frame {}, camera {c} ({}), joint {j}: keypoint {k:?} is not finite or its score is outside [0, 1]",
                                self.first_frame() + f,
                                self.cameras[c].name
                            ));
                        }
                    }
                }
            }
        }
        if let Some((f, c, j, v)) = self.heatmaps.find_invalid() {
            return bad(format!(
                "frame {f}, camera {c} ({}), joint {} ({}): heat-map value {v} is not a finite number in [0, 1]",
                self.cameras[c].name,
                j,
                crate::body::JOINT_NAMES.get(j).unwrap_or(&"?")
            ));
        }
        Ok(())
    }
}

impl Scene {
    /// The frames `first..=last` (absolute numbers) as a scene of their own.
    pub fn select_frames(&self, first: usize, last: usize) -> Result<Scene, Error> {
        let (a, b) = (self.first_frame(), self.first_frame() + self.frames() - 1);
        if first > last || first < a || last > b {
            return Err(Error::input(&self.name, format!("frames {first}..{last} are outside the data, which holds frames {a}..{b}")));
        }
        let (s, n) = (first - a, last - first + 1);
        let gt = self.gt.as_ref().map(|g| GroundTruth { frames: g.frames.iter().filter(|f| f.frame >= first && f.frame <= last).cloned().collect() });
        Ok(Scene {
            name: self.name.clone(),
            cameras: self.cameras.clone(),
            fps: self.fps,
            heatmaps: if self.peaks.is_some() || self.heat_files.is_some() {
                HeatMaps::layout_only(first, n, self.heatmaps.joints, self.heatmaps.layouts.clone())
            } else {
                self.heatmaps.slice_frames(s, n)
            },
            peaks: self.peaks.as_ref().map(|p| Peaks { sigma_px: p.sigma_px, peaks: p.peaks[s..s + n].to_vec() }),
            heat_files: self.heat_files.as_ref().map(|h| h.frames(s, n)),
            detections: self.detections.iter().map(|d| d[s..s + n].to_vec()).collect(),
            gt,
        })
    }
}
