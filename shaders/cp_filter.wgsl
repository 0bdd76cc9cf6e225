//! cp_filter: the band-wise closest-point filter (thesis section 3.5.3,
//! eq. 3.35) over every cluster at once, by segmented reductions keyed by
//! (cluster, band); floats reduce through integer atomics on an
//! order-preserving encoding, so the result does not depend on the GPU's
//! order. Entry points, in order (`reset` first when buffers are reused):
//! extent, pilot, choose, support, regate, rechoose, shift_0 ..
//! shift_{steps-1}, keep, depth, trim —
//! each pass is described in docs/stages.md ("The CP filter kernel").
//! CPU twin: src/cpu/cp_filter.rs (same operations, same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform CpFilterParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) labels: array<u32> (cluster of each point, 0xffffffff = none)
//!   @binding(3) extent: array<atomic<u32>> (2 per cluster: encoded min, max height)
//!   @binding(4) pilots: array<atomic<u32>> (PW per band: encoded min z, pilot
//!     index, points, points the pilot keeps, gated encoded min z, gated index,
//!     kept points' depth sum (i32 bits), kept points, then per shift step
//!     its window's depth sum (i32 bits) and points)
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
    min_support: f32,
    gate: f32,
    depth_trim: f32,
    shift_steps: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const PW: u32 = 16u; // words per band in `pilots`
const SHIFT_WORDS: u32 = 8u; // the first shift step's words
const MAX_SHIFT_STEPS: u32 = 4u; // CPU: layout::MAX_SHIFT_STEPS
// Fixed-point units per threshold of a kept point's depth behind its pilot
// (CPU twin: cpu::cp_filter::DEPTH_UNITS).
const DEPTH_UNITS: f32 = 4096.0;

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

/// The threshold of a pilot at depth z.
fn threshold_at(z: f32) -> f32 {
    return select(params.threshold, params.threshold * max(z, 1.0), params.range_scaled != 0u);
}

/// |p - q|² in the band plane (eq. 3.35: the part along the soil normal removed).
fn apart2(p: vec4<f32>, pp: vec4<f32>) -> f32 {
    let n = params.plane;
    let d = vec3<f32>(p.x - pp.x, p.y - pp.y, p.z - pp.z);
    let dn = d.x * n.x + d.y * n.y + d.z * n.z;
    let v = vec3<f32>(d.x - n.x * dn, d.y - n.y * dn, d.z - n.z * dn);
    return v.x * v.x + v.y * v.y + v.z * v.z;
}

/// Is band k trusted: not empty, and its pilot keeps at least `min_support` of it?
fn trusted(k: u32) -> bool {
    let total = atomicLoad(&pilots[PW * k + 2u]);
    return total > 0u && f32(atomicLoad(&pilots[PW * k + 3u])) >= params.min_support * f32(total);
}

/// Before `extent_pass` when the buffers are reused: extent minima to the
/// largest code, maxima to 0, pilots to none and their counts to 0 (the
/// host's initial values, `gpu::cp_filter::pilots_init`).
@compute @workgroup_size(WG_SIZE)
fn reset(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i < 2u * params.n_clusters {
        atomicStore(&extent[i], select(0u, 0xffffffffu, i % 2u == 0u));
    }
    if i < PW * params.n_clusters * params.n_bands {
        let w = i % PW;
        atomicStore(&pilots[i], select(0xffffffffu, 0u, w == 2u || w == 3u || w >= 6u));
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
        atomicMin(&pilots[PW * k], encode(points[i].z));
    }
}

@compute @workgroup_size(WG_SIZE)
fn choose(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k != 0xffffffffu && encode(points[i].z) == atomicLoad(&pilots[PW * k]) {
        atomicMin(&pilots[PW * k + 1u], i);
    }
}

@compute @workgroup_size(WG_SIZE)
fn support(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k == 0xffffffffu {
        return;
    }
    let pp = points[atomicLoad(&pilots[PW * k + 1u])];
    let t = threshold_at(pp.z);
    atomicAdd(&pilots[PW * k + 2u], 1u);
    if apart2(points[i], pp) <= t * t {
        atomicAdd(&pilots[PW * k + 3u], 1u);
    }
}

/// Is point i of suspect band k within `gate` × the threshold of the pilot
/// of the nearest trusted band of its cluster (above first)? False with none.
fn in_gate(i: u32, k: u32) -> bool {
    let nb = params.n_bands;
    let b = k % nb;
    let first = k - b;
    var r = 0xffffffffu;
    for (var d = 1u; d < nb; d = d + 1u) {
        if b + d < nb && trusted(first + b + d) {
            r = first + b + d;
            break;
        }
        if b >= d && trusted(first + b - d) {
            r = first + b - d;
            break;
        }
    }
    if r == 0xffffffffu {
        return false;
    }
    let rp = points[atomicLoad(&pilots[PW * r + 1u])];
    let g = params.gate * threshold_at(rp.z);
    return apart2(points[i], rp) <= g * g;
}

@compute @workgroup_size(WG_SIZE)
fn regate(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k != 0xffffffffu && !trusted(k) && in_gate(i, k) {
        atomicMin(&pilots[PW * k + 4u], encode(points[i].z));
    }
}

@compute @workgroup_size(WG_SIZE)
fn rechoose(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k != 0xffffffffu && encode(points[i].z) == atomicLoad(&pilots[PW * k + 4u]) && in_gate(i, k) {
        atomicMin(&pilots[PW * k + 5u], i);
    }
}

/// The pilot pp's view direction in the band plane, unnormalised, and its
/// length in w (0 on the soil normal through the camera; CPU: view).
fn view(pp: vec4<f32>) -> vec4<f32> {
    let q = params.plane;
    let pn = pp.x * q.x + pp.y * q.y + pp.z * q.z;
    let v = vec3<f32>(pp.x - q.x * pn, pp.y - q.y * pn, pp.z - q.z * pn);
    return vec4<f32>(v, sqrt(v.x * v.x + v.y * v.y + v.z * v.z));
}

/// The centre of band k's window after `steps` shift steps: the pilot pp
/// moved back along its view direction in the band plane by the mean of the
/// last of those steps whose window held a point (CPU: window_centre).
fn window_centre(k: u32, pp: vec4<f32>, t: f32, steps: u32) -> vec4<f32> {
    var s = 0.0;
    for (var j = 0u; j < min(steps, MAX_SHIFT_STEPS); j = j + 1u) {
        let count = atomicLoad(&pilots[PW * k + SHIFT_WORDS + 2u * j + 1u]);
        if count > 0u {
            s = f32(bitcast<i32>(atomicLoad(&pilots[PW * k + SHIFT_WORDS + 2u * j]))) / f32(count);
        }
    }
    let vl = view(pp);
    let v = vl.xyz;
    let len = vl.w;
    if !(len > 0.0) {
        return pp;
    }
    let f = s / DEPTH_UNITS * t / len;
    return vec4<f32>(pp.x + v.x * f, pp.y + v.y * f, pp.z + v.z * f, pp.w);
}

/// Shift step j: the depth sum and count of band k's points inside the
/// window of step j (the pilot's moved by the steps before).
fn shift_step(i: u32, j: u32) {
    if i >= params.n_points {
        return;
    }
    let k = band_of(i);
    if k == 0xffffffffu {
        return;
    }
    let pp = pilot_of(k);
    let t = threshold_at(pp.z);
    if apart2(points[i], window_centre(k, pp, t, j)) <= t * t {
        atomicAdd(&pilots[PW * k + SHIFT_WORDS + 2u * j], bitcast<u32>(quantised_depth(points[i], pp, t)));
        atomicAdd(&pilots[PW * k + SHIFT_WORDS + 2u * j + 1u], 1u);
    }
}

@compute @workgroup_size(WG_SIZE)
fn shift_0(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    shift_step(linear_index(gid, nwg), 0u);
}

@compute @workgroup_size(WG_SIZE)
fn shift_1(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    shift_step(linear_index(gid, nwg), 1u);
}

@compute @workgroup_size(WG_SIZE)
fn shift_2(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    shift_step(linear_index(gid, nwg), 2u);
}

@compute @workgroup_size(WG_SIZE)
fn shift_3(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    shift_step(linear_index(gid, nwg), 3u);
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
    let pp = pilot_of(k);
    let t = threshold_at(pp.z);
    keep[i] = select(0u, 1u, apart2(points[i], window_centre(k, pp, t, params.shift_steps)) <= t * t);
}

/// Band k's pilot point: the gated one of a suspect band, else the nearest.
fn pilot_of(k: u32) -> vec4<f32> {
    let gated = atomicLoad(&pilots[PW * k + 5u]);
    return points[select(atomicLoad(&pilots[PW * k + 1u]), gated, gated != 0xffffffffu)];
}

/// Depth of p behind the pilot pp along the pilot's view direction in the
/// band plane (0 when the pilot lies on the soil normal through the camera),
/// in units of t / DEPTH_UNITS, rounded.
fn quantised_depth(p: vec4<f32>, pp: vec4<f32>, t: f32) -> i32 {
    let vl = view(pp);
    let v = vl.xyz;
    let len = vl.w;
    if !(len > 0.0) {
        return 0;
    }
    let d = ((p.x - pp.x) * v.x + (p.y - pp.y) * v.y + (p.z - pp.z) * v.z) / len;
    return i32(floor(d / t * DEPTH_UNITS + 0.5));
}

/// Band of kept point i, or 0xffffffff (not kept, or in a flat cluster).
fn kept_band(i: u32) -> u32 {
    if i >= params.n_points || params.depth_trim <= 0.0 || keep[i] == 0u {
        return 0xffffffffu;
    }
    return band_of(i);
}

@compute @workgroup_size(WG_SIZE)
fn depth_pass(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let k = kept_band(i);
    if k == 0xffffffffu {
        return;
    }
    let pp = pilot_of(k);
    atomicAdd(&pilots[PW * k + 6u], bitcast<u32>(quantised_depth(points[i], pp, threshold_at(pp.z))));
    atomicAdd(&pilots[PW * k + 7u], 1u);
}

@compute @workgroup_size(WG_SIZE)
fn trim_pass(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let k = kept_band(i);
    if k == 0xffffffffu {
        return;
    }
    let pp = pilot_of(k);
    let mean = f32(bitcast<i32>(atomicLoad(&pilots[PW * k + 6u]))) / f32(atomicLoad(&pilots[PW * k + 7u]));
    if abs(f32(quantised_depth(points[i], pp, threshold_at(pp.z))) - mean) > params.depth_trim * DEPTH_UNITS {
        keep[i] = 0u;
    }
}
