//! Every option that shapes a reconstruction, in one plain struct with defaults.

use crate::associate::AssocConfig;
use crate::crf::CrfParams;
use crate::error::{Error, Result};
use crate::hypotheses::HypConfig;
use crate::identities::TrackConfig;
use crate::output::up::UpChoice;
use serde::{Deserialize, Serialize};

/// Frames of a temporal window unless `Config::window` says otherwise (see `reconstruct`).
pub const DEFAULT_WINDOW: usize = 512;

/// At this frame rate or more a joint moves a few millimetres between frames, less than the
/// spacing of 64 hypotheses, so the chosen one's spacing is the jitter: with 128 the Pose2Sim
/// demo (60 fps) has 2.97 mm of jitter against 3.62 from its BlazePose keypoints, 3.63 against
/// 4.49 from MoveNet's maps (means over seeds 0-3); on Shelf (25 fps) 128 changed PCP by -0.13
/// (docs/DESIGN.md). The BP's time doubles.
pub const HIGH_FRAME_RATE: f32 = 50.0;
pub const HIGH_RATE_HYPOTHESES: usize = 128;

/// Frames of heat maps per chunk unless `Config::chunk_frames` says otherwise.
pub const DEFAULT_CHUNK_FRAMES: usize = 64;

/// Every option that shapes a reconstruction. Plain fields with defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    pub association: AssocConfig,
    pub tracking: TrackConfig,
    pub hypotheses: HypConfig,
    pub crf: CrfParams,
    /// Frames of heat maps per chunk (0: `DEFAULT_CHUNK_FRAMES`); no effect on the result.
    #[serde(skip)]
    pub chunk_frames: usize,
    /// Frames per temporal window (0: the whole clip in one); see `reconstruct`.
    pub window: usize,
    /// The exports write joints whose confidence is below this as gaps (`output::export`).
    pub min_confidence: f32,
    /// The world's up: the shins' rise term of the CRF (`LimbBone`), the floor's check on the
    /// evidence (`evidence::check_floor`) and the y-up exports.
    /// Auto detects it from the joints two views triangulated (`up::detect`).
    pub up: UpChoice,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            association: AssocConfig::default(),
            tracking: TrackConfig::default(),
            hypotheses: HypConfig::default(),
            crf: CrfParams::default(),
            chunk_frames: 0,
            window: DEFAULT_WINDOW,
            min_confidence: 0.0,
            up: UpChoice::Auto,
        }
    }
}

impl Config {
    /// The defaults for a clip recorded at `fps` frames per second: the temporal sigma (5 cm
    /// of second difference at 25 fps) scales with the square of the frame interval, and at
    /// `HIGH_FRAME_RATE` or more each joint gets `HIGH_RATE_HYPOTHESES`.
    pub fn for_frame_rate(fps: f32) -> Config {
        let mut c = Config::default();
        c.crf.temporal_sigma_m *= (25.0 / fps).powi(2);
        if fps >= HIGH_FRAME_RATE {
            c.hypotheses.m = HIGH_RATE_HYPOTHESES;
        }
        c
    }

    /// Frames two consecutive windows share: context for the frames near a border, and the
    /// frames on which identities are carried from one window to the next.
    pub fn overlap(&self) -> usize {
        (self.window / 8).clamp(4, 64)
    }

    /// Progress steps of one window (`reconstruct_window`): hypotheses and data term, then one
    /// per BP iteration.
    pub(crate) fn steps_per_window(&self) -> u64 {
        self.crf.iterations as u64 + 1
    }

    pub fn check(&self) -> Result<()> {
        if self.window != 0 && self.window < 16 {
            return Err(Error::Config(format!("--window must be 0 (the whole clip) or at least 16 frames, got {}", self.window)));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(Error::Config(format!("--min-confidence must be between 0 and 1, got {}", self.min_confidence)));
        }
        let t = &self.tracking;
        if !(t.link_gap_s >= 0.0 && t.link_gap_s <= 3600.0) {
            return Err(Error::Config(format!("--link-gap must be between 0 and 3600 seconds, got {}", t.link_gap_s)));
        }
        if !(t.min_duration_s >= 0.0 && t.min_duration_s <= 3600.0) {
            return Err(Error::Config(format!("--min-duration must be between 0 and 3600 seconds, got {}", t.min_duration_s)));
        }
        self.crf.check()?;
        let m = self.hypotheses.m;
        if m == 0 || m % 8 != 0 || m > crate::bp::cpu::MAX_M {
            return Err(Error::Config(format!("--hypotheses must be a multiple of 8 between 8 and {}, got {m}", crate::bp::cpu::MAX_M)));
        }
        if !(self.association.iou_min >= 0.0 && self.association.iou_min <= 1.0) {
            return Err(Error::Config(format!("--iou must be in [0, 1], got {}", self.association.iou_min)));
        }
        if !(self.association.ray_distance_m > 0.0) {
            return Err(Error::Config("--ray-distance must be positive (metres)".into()));
        }
        Ok(())
    }
}

