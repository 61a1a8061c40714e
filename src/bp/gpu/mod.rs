//! The GPU engine (wgpu): one file per shader.
