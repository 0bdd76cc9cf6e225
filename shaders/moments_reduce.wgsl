//! moments_reduce.wgsl: a workgroup's sum of its invocations' moment terms
//! (count, Σd and the upper triangle of Σd dᵀ of offsets d from an origin)
//! by a halving tree in workgroup memory, as one `Moments`; shared by
//! plane_fit (a plane's inliers) and mhm_select (l_max's members).
#import common
#import ransac_common

var<workgroup> moments_acc: array<array<f32, 10>, 256>;

/// The terms of offset `d` (count 1), or zeros when `keep` is false.
fn moment_terms(d: vec3<f32>, keep: bool) -> array<f32, 10> {
    var v: array<f32, 10>;
    for (var k = 0u; k < 10u; k = k + 1u) {
        v[k] = 0.0;
    }
    if keep {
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
    return v;
}

/// The sum of `v` over the workgroup (`l`: the local index), valid in
/// invocation 0. Call it in uniform control flow (it has barriers).
fn reduce_moments(l: u32, v: array<f32, 10>) -> Moments {
    moments_acc[l] = v;
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if l < off {
            for (var k = 0u; k < 10u; k = k + 1u) {
                moments_acc[l][k] = moments_acc[l][k] + moments_acc[l + off][k];
            }
        }
    }
    workgroupBarrier();
    let a = moments_acc[0];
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
    return m;
}
