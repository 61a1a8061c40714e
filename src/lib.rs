//! posefuse: multi-view, multi-person 3D human pose from 2D heat maps (Schwarcz & Pollard 2018).
//!
//! calibration + per-camera heat maps -> association -> M hypotheses per joint and frame ->
//! CRF (data, temporal, collision) -> sum-product BP on the GPU or CPU -> 3D poses.

pub mod assemble;
pub mod batch;
pub mod associate;
pub mod bench;
pub mod body;
pub mod bp;
pub mod camera;
pub mod config;
pub mod crf;
pub mod datasets;
pub mod error;
pub mod eval;
pub mod evidence;
pub mod fastmath;
pub mod gpu;
pub mod head;
pub mod heatmap;
pub mod hypotheses;
pub mod identities;
pub mod input;
pub mod io;
pub mod live;
pub mod motion;
pub mod overlay;
pub mod pipeline;
pub mod plot;
pub mod poses;
pub mod report;
pub mod rng;
pub mod scene;
pub mod skeleton;
pub mod synth;
pub mod up;
pub mod verify;

pub use error::{Error, Result};
pub use config::Config;
pub use pipeline::{Progress, reconstruct, reconstruct_with_progress};
pub use poses::{PoseFrame, Reconstruction};
pub use scene::Scene;
