//! GPU kernels against their CPU twins, on whatever adapter wgpu finds
//! (lavapipe in CI), plus the shader-level checks: every `.wgsl` validates
//! with naga and every shared struct matches its WGSL twin's layout.
//! One module per kernel, named as its shader.

// Index loops compare GPU and CPU arrays element by element, as the kernels index them.
#![allow(clippy::needless_range_loop)]

mod cluster;
mod cluster_select;
mod common;
mod cp_filter;
mod depth_to_points;
mod layout;
mod mask_warp;
mod mhm_group;
mod mhm_normals;
mod mhm_select;
mod plane_filter;
mod plane_fit;
mod plane_solve;
mod ransac_hypotheses;
mod ransac_score;
mod residual;
mod shaders;
mod spear_model;
