//! What a reconstruction gives: poses per person and frame, and how it went.

use crate::model::body::NUM_JOINTS;
use serde::Serialize;

/// One person at one frame: joints (x, y, z metres, confidence).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseFrame {
    pub person: usize,
    /// Absolute frame number.
    pub frame: usize,
    pub joints: [[f32; 4]; NUM_JOINTS],
    /// How many cameras saw each joint: the views whose 2D detection of the person holds it
    /// (`evidence`); 0 where a joint's position comes from the priors alone.
    pub views: [u8; NUM_JOINTS],
}

#[derive(Clone, Debug)]
pub struct Reconstruction {
    pub poses: Vec<PoseFrame>,
    pub people: usize,
    /// The chosen hypothesis of every variable (for engine comparisons).
    pub chosen: Vec<u32>,
    /// Seconds per stage, in pipeline order.
    pub timings: Vec<(&'static str, f64)>,
    pub backend: String,
    /// What tracking did: the ghosts left out (or kept), the duplicates merged.
    pub tracking: Tracked,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GhostReason {
    /// Most frames are not a person's (`identities::piece::looks_like_a_person`).
    NotAPerson,
    /// Shorter than `TrackConfig::min_duration_s`.
    TooShort,
}

impl std::fmt::Display for GhostReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            GhostReason::NotAPerson => "not a person",
            GhostReason::TooShort => "too short",
        })
    }
}

/// An identity that was not a person.
#[derive(Clone, Debug, Serialize)]
pub struct Ghost {
    /// Its id in the output, when kept.
    pub id: Option<usize>,
    pub first_frame: usize,
    pub last_frame: usize,
    pub frames: usize,
    pub reason: GhostReason,
}

/// What tracking (`identities::track`) did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Tracked {
    /// People in the output, ids 0..people.
    pub people: usize,
    pub ghosts: Vec<Ghost>,
    /// Poses left out because another piece had the same person at the same frame.
    pub duplicate_poses: usize,
}
