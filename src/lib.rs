//! posefuse: multi-view, multi-person 3D human pose from 2D heat maps (Schwarcz & Pollard 2018).
//!
//! calibration + per-camera heat maps -> association -> M hypotheses per joint and frame ->
//! CRF (data, temporal, collision and limb factors) -> sum-product BP on the GPU or CPU ->
//! 3D poses -> identities over the whole recording.
//!
//! The stages, in order: `detect` (the 2D network on every camera's video), then the files at
//! this level: `associate`, `evidence`, `hypotheses`, `crf`, `bp` (the schedule and its two
//! engines), `pipeline` (windows of frames, `head`'s rule), `identities`. `model` holds what
//! they share (body, skeleton, cameras, heat maps), `input` what a user points posefuse at,
//! `output` what it writes, `eval` the scores and motion figures, `modes` the runs beyond one
//! reconstruction (batch, live, bench, verify).

pub mod associate;
pub mod bp;
pub mod config;
pub mod crf;
pub mod detect;
pub mod error;
pub mod eval;
pub mod evidence;
pub mod fastmath;
pub mod head;
pub mod hypotheses;
pub mod identities;
pub mod input;
pub mod model;
pub mod modes;
pub mod output;
pub mod pipeline;
pub mod poses;
pub mod rng;

pub use error::{Error, Result};
pub use config::Config;
pub use pipeline::{Progress, reconstruct, reconstruct_with_progress};
pub use poses::{PoseFrame, Reconstruction};
pub use input::scene::Scene;
