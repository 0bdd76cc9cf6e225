//! mhm_common.wgsl: the MHM uniform and the group-membership test, shared by
//! mhm_normals, mhm_group and mhm_select.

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

/// Is sample m (normal nm, point sm) in candidate c's group (thesis eqs.
/// 3.7-3.8)? Parallel normals within ψ1 and m within ψ2 of c's plane; no
/// square roots (keep in sync with src/cpu/mhm_group.rs::is_member).
fn mhm_is_member(p: MhmParams, nc: vec4<f32>, sc: vec4<f32>, nm: vec4<f32>, sm: vec4<f32>) -> bool {
    if nc.w <= 0.0 || nm.w <= 0.0 {
        return false;
    }
    let dp = nc.x * nm.x + nc.y * nm.y + nc.z * nm.z;
    let ncc = nc.x * nc.x + nc.y * nc.y + nc.z * nc.z;
    let nmm = nm.x * nm.x + nm.y * nm.y + nm.z * nm.z;
    if !(dp > 0.0 && dp * dp >= p.psi1 * p.psi1 * ncc * nmm) {
        return false;
    }
    let e = nc.x * (sm.x - sc.x) + nc.y * (sm.y - sc.y) + nc.z * (sm.z - sc.z);
    return e * e <= p.psi2 * p.psi2 * ncc;
}
