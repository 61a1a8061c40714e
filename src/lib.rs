//! posefuse: multi-view, multi-person 3D human pose from 2D heat maps (Schwarcz & Pollard 2018).
//!
//! calibration + per-camera heat maps -> association -> M hypotheses per joint and frame ->
//! CRF (data, temporal, collision) -> sum-product BP on the GPU or CPU -> 3D poses.

pub mod associate;
pub mod bp;
pub mod config;
pub mod crf;
pub mod error;
pub mod eval;
pub mod evidence;
pub mod fastmath;
pub mod head;
pub mod hypotheses;
pub mod identities;
pub mod pipeline;
pub mod input;
pub mod model;
pub mod modes;
pub mod output;
pub mod poses;
pub mod rng;

pub use error::{Error, Result};
pub use config::Config;
pub use pipeline::{Progress, reconstruct, reconstruct_with_progress};
pub use poses::{PoseFrame, Reconstruction};
pub use input::scene::Scene;
