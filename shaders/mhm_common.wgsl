//! mhm_common.wgsl: the MHM uniform, shared by mhm_normals and mhm_group.

// Keep in sync with src/layout.rs::MhmParams.
struct MhmParams {
    width: u32,
    height: u32,
    alpha: u32,
    beta: u32,
    win_rows: u32,
    win_cols: u32,
    min_points: u32,
    n_cols: u32,
    n_rows: u32,
    psi1: f32,
    psi2: f32,
    _pad0: u32,
}
