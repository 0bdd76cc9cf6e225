//! cp_filter: the band-wise closest-point filter (thesis section 3.5.3,
//! eq. 3.35) over every cluster at once, by segmented reductions keyed by
//! (cluster, band). Entry points, in order (`reset` first when buffers are reused):
//!   extent — per cluster, the lowest and highest height above the soil plane
//!   pilot  — per (cluster, band), the smallest camera z (the pilot point's depth)
//!   choose — per (cluster, band), the lowest index with that z (the pilot point)
//!   keep   — per point, 1 when within `threshold` (× max(1, pilot z / 1 m)
//!            when `range_scaled`) of its band's pilot point, measured in the
//!            band plane; 0 for a flying pixel
//! Floats are reduced with integer atomics on an order-preserving encoding,
//! so the result does not depend on the order the GPU runs in.
//! CPU twin: src/cpu/cp_filter.rs (same operations, same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform CpFilterParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) labels: array<u32> (cluster of each point, 0xffffffff = none)
//!   @binding(3) extent: array<atomic<u32>> (2 per cluster: encoded min, max height)
//!   @binding(4) pilots: array<atomic<u32>> (2 per band: encoded min z, pilot index)
//!   @binding(5) keep: array<u32> (written)
#import common

// Keep in sync with src/layout.rs::CpFilterParams.
struct CpFilterParams {
    plane: vec4<f32>,
    n_points: u32,
    n_clusters: u32,
    n_bands: u32,
    threshold: f32,
    range_scaled: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: CpFilterParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read_write> extent: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> pilots: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> keep: array<u32>;

fn height(p: vec4<f32>) -> f32 {
    let q = params.plane;
    return q.x * p.x + q.y * p.y + q.z * p.z + q.w;
}

/// Band of point i, or 0xffffffff.
fn band_of(i: u32) -> u32 {
    let c = labels[i];
    if c >= params.n_clusters {
        return 0xffffffffu;
    }
    let lo = decode(atomicLoad(&extent[2u * c]));
    let hi = decode(atomicLoad(&extent[2u * c + 1u]));
    if !(hi > lo) {
        return 0xffffffffu;
    }
    let step = (hi - lo) / f32(params.n_bands);
    let b = min(u32((height(points[i]) - lo) / step), params.n_bands - 1u);
    return c * params.n_bands + b;
}

/// Before `extent_pass` when the buffers are reused: extent minima to the
/// largest code, maxima to 0, pilots to none (the host's initial values).
@compute @workgroup_size(WG_SIZE)
fn reset(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i < 2u * params.n_clusters {
        atomicStore(&extent[i], select(0u, 0xffffffffu, i % 2u == 0u));
    }
    if i < 2u * params.n_clusters * params.n_bands {
        atomicStore(&pilots[i], 0xffffffffu);
    }
}

@compute @workgroup_size(WG_SIZE)
fn extent_pass(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points || labels[i] >= params.n_clusters {
        return;
    }
    let e = encode(height(points[i]));
    atomicMin(&extent[2u * labels[i]], e);
    atomicMax(&extent[2u * labels[i] + 1u], e);
}

@compute @workgroup_size(WG_SIZE)
fn pilot(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k != 0xffffffffu {
        atomicMin(&pilots[2u * k], encode(points[i].z));
    }
}

@compute @workgroup_size(WG_SIZE)
fn choose(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k != 0xffffffffu && encode(points[i].z) == atomicLoad(&pilots[2u * k]) {
        atomicMin(&pilots[2u * k + 1u], i);
    }
}

@compute @workgroup_size(WG_SIZE)
fn keep_pass(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let c = labels[i];
    if c >= params.n_clusters {
        keep[i] = 0u;
        return;
    }
    let k = band_of(i);
    if k == 0xffffffffu {
        keep[i] = 1u; // a flat cluster: nothing to filter
        return;
    }
    let p = points[i];
    let pp = points[atomicLoad(&pilots[2u * k + 1u])];
    let n = params.plane;
    let d = vec3<f32>(p.x - pp.x, p.y - pp.y, p.z - pp.z);
    let dn = d.x * n.x + d.y * n.y + d.z * n.z;
    let v = vec3<f32>(d.x - n.x * dn, d.y - n.y * dn, d.z - n.z * dn);
    let t = select(params.threshold, params.threshold * max(pp.z, 1.0), params.range_scaled != 0u);
    keep[i] = select(0u, 1u, v.x * v.x + v.y * v.y + v.z * v.z <= t * t);
}
