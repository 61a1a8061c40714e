//! What a reconstruction gives: poses per person and frame, and how it went.

use crate::body::NUM_JOINTS;

/// One person at one frame: joints (x, y, z metres, confidence).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseFrame {
    pub person: usize,
    /// Absolute frame number.
    pub frame: usize,
    pub joints: [[f32; 4]; NUM_JOINTS],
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
}

