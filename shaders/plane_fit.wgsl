//! plane_fit: moments of the inliers of a plane (in `Hypothesis` form, from
//! `plane[0]`), about its point p0: one `Moments` per workgroup of 256
//! points, by a tree reduction in workgroup memory (moments_reduce). The
//! CPU backend sums the partials in f64 and solves the 3x3 eigenproblem (src/cpu/plane_fit.rs);
//! the GPU frame sums and solves them on the GPU (plane_solve, f32).
//!
//! Invalid points (w = 0) never count. Point i < n_points is
//! points[i * stride] (stride 0 or 1: all; MHM refines on an even subsample).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform PlaneFitParams
//!   @binding(1) plane: array<Hypothesis> (plane[0] is used)
//!   @binding(2) points: array<vec4<f32>>
//!   @binding(3) partials: array<Moments> (written, one per workgroup)
#import common
#import ransac_common
#import moments_reduce

// Keep in sync with src/layout.rs::PlaneFitParams (Moments: ransac_common).
struct PlaneFitParams {
    n_points: u32,
    stride: u32,
    _pad1: u32,
    _pad2: u32,
}


@group(0) @binding(0) var<uniform> params: PlaneFitParams;
@group(0) @binding(1) var<storage, read> plane: array<Hypothesis>;
@group(0) @binding(2) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> partials: array<Moments>;

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let h = plane[0];
    var keep = false;
    var d = vec3<f32>(0.0);
    if i < params.n_points {
        let q = points[i * max(params.stride, 1u)];
        let p = q.xyz;
        keep = inlier_test(h, p).x != 0u && q.w > 0.0;
        d = vec3<f32>(p.x - h.p0.x, p.y - h.p0.y, p.z - h.p0.z);
    }
    let m = reduce_moments(lid.x, moment_terms(d, keep));
    if lid.x == 0u {
        partials[wid.x + wid.y * nwg.x] = m;
    }
}
