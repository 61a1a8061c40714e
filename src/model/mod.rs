//! The model the stages share: the body (joints), its skeleton (bones and lengths), the
//! cameras (projection, rays, triangulation) and heat maps (storage and sampling).

pub mod body;
pub mod camera;
pub mod heatmap;
pub mod skeleton;
