//! ransac_common.wgsl: the RANSAC uniform and the inlier test shared by
//! ransac_hypotheses, ransac_score and plane_fit (`#import ransac_common`).
#import common

// Keep in sync with src/layout.rs::RansacParams.
struct RansacParams {
    n_points: u32,
    n_hypotheses: u32,
    n_samples: u32,
    seed: u32,
    threshold: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

/// Point against plane: x = 1 for an inlier, y = its quantised MSAC cost
/// (keep in sync with src/cpu/ransac_score.rs::test).
/// Scored points per invocation of ransac_score's `score`: a workgroup
/// scores WG_SIZE · SCORE_PER of them for one hypothesis, summing in
/// registers, then once into its workgroup's totals. Keep in sync with
/// `src/cpu/ransac_score.rs::SCORE_PER` (a kernel test compares them).
const SCORE_PER: u32 = 16u;

fn inlier_test(h: Hypothesis, p: vec3<f32>) -> vec2<u32> {
    let e = h.n.x * (p.x - h.p0.x) + h.n.y * (p.y - h.p0.y) + h.n.z * (p.z - h.p0.z);
    let e2 = e * e;
    if e2 <= h.t2nn {
        return vec2<u32>(1u, u32(i32(min(e2 * h.cost_scale, 65535.0))));
    }
    return vec2<u32>(0u, 65535u);
}

/// One workgroup's inlier moments about p0 (plane_fit writes them, plane_solve
/// sums them; keep in sync with src/layout.rs::Moments).
struct Moments {
    count: u32,
    sx: f32,
    sy: f32,
    sz: f32,
    sxx: f32,
    sxy: f32,
    sxz: f32,
    syy: f32,
    syz: f32,
    szz: f32,
    _pad0: u32,
    _pad1: u32,
}
