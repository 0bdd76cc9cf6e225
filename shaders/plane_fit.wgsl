//! plane_fit: moments of the inliers of a plane (in `Hypothesis` form, from
//! `plane[0]`), about its point p0: one `Moments` per workgroup of 256
//! points, by a tree reduction in workgroup memory. The CPU backend sums the
//! partials in f64 and solves the 3x3 eigenproblem (src/cpu/plane_fit.rs);
//! the GPU frame sums and solves them on the GPU (plane_solve, f32).
//!
//! Invalid points (w = 0) never count.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform PlaneFitParams
//!   @binding(1) plane: array<Hypothesis> (plane[0] is used)
//!   @binding(2) points: array<vec4<f32>>
//!   @binding(3) partials: array<Moments> (written, one per workgroup)
#import common
#import ransac_common

// Keep in sync with src/layout.rs::PlaneFitParams (Moments: ransac_common).
struct PlaneFitParams {
    n_points: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}


@group(0) @binding(0) var<uniform> params: PlaneFitParams;
@group(0) @binding(1) var<storage, read> plane: array<Hypothesis>;
@group(0) @binding(2) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> partials: array<Moments>;

var<workgroup> acc: array<array<f32, 10>, 256>;

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let h = plane[0];
    var v: array<f32, 10>;
    for (var k = 0u; k < 10u; k = k + 1u) {
        v[k] = 0.0;
    }
    if i < params.n_points {
        let q = points[i];
        let p = q.xyz;
        if inlier_test(h, p).x != 0u && q.w > 0.0 {
            let d = vec3<f32>(p.x - h.p0.x, p.y - h.p0.y, p.z - h.p0.z);
            v[0] = 1.0;
            v[1] = d.x;
            v[2] = d.y;
            v[3] = d.z;
            v[4] = d.x * d.x;
            v[5] = d.x * d.y;
            v[6] = d.x * d.z;
            v[7] = d.y * d.y;
            v[8] = d.y * d.z;
            v[9] = d.z * d.z;
        }
    }
    acc[lid.x] = v;
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if lid.x < off {
            for (var k = 0u; k < 10u; k = k + 1u) {
                acc[lid.x][k] = acc[lid.x][k] + acc[lid.x + off][k];
            }
        }
    }
    workgroupBarrier();
    if lid.x == 0u {
        let a = acc[0];
        var m: Moments;
        m.count = u32(a[0]);
        m.sx = a[1];
        m.sy = a[2];
        m.sz = a[3];
        m.sxx = a[4];
        m.sxy = a[5];
        m.sxz = a[6];
        m.syy = a[7];
        m.syz = a[8];
        m.szz = a[9];
        m._pad0 = 0u;
        m._pad1 = 0u;
        partials[wid.x + wid.y * nwg.x] = m;
    }
}
