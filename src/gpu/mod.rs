//! GPU backend: the wgpu context and one host module per kernel (the shader
//! of the same name lives in `shaders/`, its CPU twin in `src/cpu/`).

pub mod cluster;
pub mod cluster_select;
pub mod context;
pub mod cp_filter;
pub mod depth_to_points;
pub mod kernel;
pub mod mask_warp;
pub mod mhm_group;
pub mod mhm_normals;
pub mod mhm_select;
pub mod plane_filter;
pub mod plane_fit;
pub mod plane_solve;
pub mod ransac_hypotheses;
pub mod ransac_score;
pub mod residual;
pub mod shaders;
pub mod spear_model;

pub use context::{GpuContext, GpuOptions};
