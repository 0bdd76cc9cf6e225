//! CPU twins of the GPU kernels: the test oracle and the backend where no GPU
//! adapter exists. One module per kernel, named as its shader.

pub mod cluster;
pub mod cluster_select;
pub mod cp_filter;
pub mod depth_to_points;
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
pub mod spear_model;
