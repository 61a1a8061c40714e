//! The summary of a reconstruction that `posefuse reconstruct` prints (as a table, or as one
//! JSON object with `--json`): the scene, the people found, seconds per stage, the files
//! written, and the scores: PCP and MPJPE against ground truth where the scene has it, and the
//! measures that need none (`motion`: bone lengths, jitter, reprojection error).

use crate::eval::identity::IdentityEvaluation;
use crate::eval::{Evaluation, evaluate};
use crate::identities::Tracked;
use crate::evidence::MIN_EVIDENCE_SCORE;
use crate::eval::motion::{Motion, Reprojection, motion, reprojection};
use crate::poses::{PoseFrame, Reconstruction};
use crate::input::scene::Scene;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize)]
pub struct Pcp {
    pub mean_endpoint: f64,
    pub strict: f64,
}

/// One identity of the output: its frames and the first and last of them.
#[derive(Clone, Debug, Serialize)]
pub struct Identity {
    pub id: usize,
    pub frames: usize,
    pub first_frame: usize,
    pub last_frame: usize,
}

/// The identities of `poses`, by id.
pub fn identities(poses: &[PoseFrame]) -> Vec<Identity> {
    let mut by: std::collections::BTreeMap<usize, Identity> = Default::default();
    for p in poses {
        let e = by.entry(p.person).or_insert(Identity { id: p.person, frames: 0, first_frame: p.frame, last_frame: p.frame });
        e.frames += 1;
        e.first_frame = e.first_frame.min(p.frame);
        e.last_frame = e.last_frame.max(p.frame);
    }
    by.into_values().collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scene: String,
    pub frames: usize,
    pub people: usize,
    pub cameras: usize,
    pub backend: String,
    /// Against the scene's ground truth (actors averaged), when it has one.
    pub pcp: Option<Pcp>,
    /// Identity measures against the ground truth (per actor: identities, switches, fragments).
    pub identity: Option<IdentityEvaluation>,
    pub mpjpe_m: Option<f64>,
    /// The identities in the output, by id.
    pub identities: Vec<Identity>,
    /// What tracking left out: ghosts (with reasons) and duplicate poses.
    pub tracking: Tracked,
    /// Seconds per stage, in pipeline order.
    pub timings_s: Vec<(String, f64)>,
    pub written: Vec<PathBuf>,
    /// Bones and jitter per person, and the reprojection error: they need no ground truth, and
    /// with it they still show a limb that stretches where PCP only counts a miss.
    pub motion: Vec<Motion>,
    pub reprojection: Reprojection,
    /// The world's up, as the y-up exports took it (None when none was written).
    pub up: Option<crate::output::up::Up>,
    #[serde(skip)]
    pub evaluation: Option<Evaluation>,
}

impl Summary {
    pub fn new(scene: &Scene, rec: &Reconstruction, written: Vec<PathBuf>) -> Summary {
        let evaluation = scene.gt.as_ref().map(|gt| evaluate(gt, &rec.poses, None, None));
        let reprojection = reprojection(scene, &rec.poses, MIN_EVIDENCE_SCORE, 0);
        if let Some((c, worst, rest)) = reprojection.suspect_camera() {
            log::warn!(
                "camera {}: reprojection median {worst:.0} px, the other cameras {rest:.0} px: its detections disagree with the others' (check its calibration's units and orientation, that its keypoint folder is its own, and the detector's output on it)",
                scene.cameras[c].name
            );
        }
        Summary {
            scene: scene.name.clone(),
            frames: scene.frames,
            people: rec.people,
            cameras: scene.cameras.len(),
            backend: rec.backend.clone(),
            pcp: evaluation.as_ref().map(|e| Pcp { mean_endpoint: e.mean_endpoint_average, strict: e.strict_average }),
            mpjpe_m: evaluation.as_ref().map(|e| e.mpjpe_m),
            identity: scene.gt.as_ref().map(|gt| crate::eval::identity::evaluate(gt, &rec.poses, None)),
            identities: identities(&rec.poses),
            tracking: rec.tracking.clone(),
            timings_s: rec.timings.iter().map(|(n, s)| (n.to_string(), *s)).collect(),
            written,
            motion: motion(&rec.poses),
            reprojection,
            up: None,
            evaluation,
        }
    }

    /// The summary as one JSON object (stage timings as an object in pipeline order).
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).expect("a summary serialises");
        let timings: serde_json::Map<String, serde_json::Value> = self.timings_s.iter().map(|(n, s)| (n.clone(), (*s).into())).collect();
        v["timings_s"] = timings.into();
        v
    }
}
