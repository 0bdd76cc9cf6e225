//! cluster: Euclidean cluster extraction (thesis section 3.6; PCL's
//! EuclideanClusterExtraction semantics) by voxel hashing and lock-free
//! union-find, at a cost that does not grow with density. Points are hashed
//! into voxels a hair under κr/√3 wide (an open-addressing table built with
//! atomics), so two points of one voxel are always closer than κr: each is
//! joined to its voxel's smallest index (its *lead*) after one test. A
//! point whose tag (w) differs from its lead's is tested against its voxel's
//! points of the same tag instead. Between a point and each of the 62
//! forward neighbour voxels (up to two away per axis) the scan stops at the
//! first close point of the same tag, or at once when the point and that
//! voxel's lead already share a root, or when the voxel's cell lies farther
//! than κr. The test is exact (dx² + dy² + dz² < κr², and the same w: a box
//! tag after the detector's mask, 1 otherwise) and unions hook the larger
//! root under the smaller, so every label ends as the smallest index of its
//! cluster — the same labels as the CPU twin
//! (src/cpu/cluster.rs::cluster_voxel).
//! Entry points, in order: init, insert, scan, scatter, link, compress.
//! `link`'s grid: x over points, y over the voxel itself (0) and the 62
//! forward offsets, z over chunks of CHUNK members, so no loop runs more
//! than CHUNK times.
//!
//! Bindings (= host bind-group order):
//!   @binding(0) params: uniform ClusterParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) keys: array<atomic<u32>> (table; 0 = empty, else voxel key + 1)
//!   @binding(3) slots: array<atomic<u32>> (count | start | fill | !lead, table_size each)
//!   @binding(4) aux: array<u32> (point's slot | items sorted by slot, n_points each)
//!   @binding(5) uf: array<atomic<u32>> (parent | size, n_points each)
//!   @binding(6) stats: array<atomic<u32>> (0: largest voxel count, 1: keys out of range)
#import common

// Keep in sync with src/layout.rs::ClusterParams.
struct ClusterParams {
    n_points: u32,
    table_size: u32,
    _pad0: u32,
    _pad1: u32,
    origin: vec4<f32>,
    r2: f32,
    /// 1 / voxel edge (κr · src/cpu/cluster.rs::VOXEL_FRACTION).
    inv_edge: f32,
    _pad2: u32,
    _pad3: u32,
}

@group(0) @binding(0) var<uniform> params: ClusterParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> keys: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> slots: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> aux: array<u32>;
@group(0) @binding(5) var<storage, read_write> uf: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> stats: array<atomic<u32>>;

/// Members scanned per `link` invocation (keep in sync with src/gpu/cluster.rs::CHUNK).
const CHUNK: u32 = 16384u;

fn cell(p: vec4<f32>) -> vec3<i32> {
    return vec3<i32>(
        i32(floor((p.x - params.origin.x) * params.inv_edge)),
        i32(floor((p.y - params.origin.y) * params.inv_edge)),
        i32(floor((p.z - params.origin.z) * params.inv_edge)),
    );
}

/// Voxel keys: 11 bits of x, 11 of y, 10 of z (src/gpu/cluster.rs::MAX_CELL).
fn in_range(c: vec3<i32>) -> bool {
    return all(c >= vec3<i32>(0)) && all(c <= vec3<i32>(2047, 2047, 1023));
}

fn pack(c: vec3<i32>) -> u32 {
    return u32(c.x) | (u32(c.y) << 11u) | (u32(c.z) << 22u);
}

/// Offset k of −2..=2 per axis, k = (dx+2) + 5(dy+2) + 25(dz+2) (62: none).
fn offset(k: u32) -> vec3<i32> {
    return vec3<i32>(i32(k % 5u) - 2, i32((k / 5u) % 5u) - 2, i32(k / 25u) - 2);
}

fn close(p: vec4<f32>, q: vec4<f32>) -> bool {
    let dx = p.x - q.x;
    let dy = p.y - q.y;
    let dz = p.z - q.z;
    return dx * dx + dy * dy + dz * dz < params.r2 && p.w == q.w;
}

/// Slot of voxel `key`, or 0xffffffff when it is not in the table.
fn lookup(key: u32) -> u32 {
    let mask = params.table_size - 1u;
    var s = hash_u32(key) & mask;
    for (var probe = 0u; probe < params.table_size; probe = probe + 1u) {
        let k = atomicLoad(&keys[s]);
        if k == key + 1u {
            return s;
        }
        if k == 0u {
            return 0xffffffffu;
        }
        s = (s + 1u) & mask;
    }
    return 0xffffffffu;
}

fn find(x: u32) -> u32 {
    var c = x;
    // Parents only ever point to smaller indices, so the walk ends; the bound
    // keeps it inside lavapipe's 65,535-iteration limit.
    for (var k = 0u; k < 65535u; k = k + 1u) {
        let p = atomicLoad(&uf[c]);
        if p == c {
            break;
        }
        c = p;
    }
    return c;
}

fn unite(a: u32, b: u32) {
    var ra = find(a);
    var rb = find(b);
    for (var attempt = 0u; attempt < 65535u; attempt = attempt + 1u) {
        if ra == rb {
            return;
        }
        let hi = max(ra, rb);
        let lo = min(ra, rb);
        let r = atomicCompareExchangeWeak(&uf[hi], hi, lo);
        if r.exchanged {
            return;
        }
        ra = find(hi);
        rb = find(lo);
    }
}

@compute @workgroup_size(WG_SIZE)
fn init(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i < params.n_points {
        atomicStore(&uf[i], i);
        atomicStore(&uf[params.n_points + i], 0u);
    }
}

@compute @workgroup_size(WG_SIZE)
fn insert(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let c = cell(points[i]);
    if !in_range(c) {
        atomicAdd(&stats[1], 1u);
        aux[i] = 0xffffffffu;
        return;
    }
    let key = pack(c);
    let mask = params.table_size - 1u;
    var s = hash_u32(key) & mask;
    for (var probe = 0u; probe < params.table_size; probe = probe + 1u) {
        let r = atomicCompareExchangeWeak(&keys[s], 0u, key + 1u);
        if r.exchanged || r.old_value == key + 1u {
            break;
        }
        if r.old_value != 0u {
            s = (s + 1u) & mask; // taken by another voxel: probe on
        } // else a spurious failure: try the same slot again
    }
    aux[i] = s;
    let count = atomicAdd(&slots[s], 1u) + 1u;
    atomicMax(&stats[0], count);
    atomicMax(&slots[3u * params.table_size + s], ~i); // the lead: the smallest index
}

fn lead_of(s: u32) -> u32 {
    return ~atomicLoad(&slots[3u * params.table_size + s]);
}

var<workgroup> wg_sums: array<u32, 256>;

/// One workgroup: start[s] = exclusive prefix of count[s].
@compute @workgroup_size(WG_SIZE)
fn scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = params.table_size;
    let per = (t + WG_SIZE - 1u) / WG_SIZE;
    let start = min(lid.x * per, t);
    let end = min(start + per, t);
    var s = 0u;
    for (var k = start; k < end; k = k + 1u) {
        s = s + atomicLoad(&slots[k]);
    }
    wg_sums[lid.x] = s;
    for (var off = 1u; off < WG_SIZE; off = off * 2u) {
        workgroupBarrier();
        var v = wg_sums[lid.x];
        if lid.x >= off {
            v = v + wg_sums[lid.x - off];
        }
        workgroupBarrier();
        wg_sums[lid.x] = v;
    }
    workgroupBarrier();
    var run = wg_sums[lid.x] - s;
    for (var k = start; k < end; k = k + 1u) {
        atomicStore(&slots[t + k], run);
        run = run + atomicLoad(&slots[k]);
    }
}

@compute @workgroup_size(WG_SIZE)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let s = aux[i];
    if s == 0xffffffffu {
        return;
    }
    let t = params.table_size;
    let pos = atomicAdd(&slots[2u * t + s], 1u);
    aux[params.n_points + atomicLoad(&slots[t + s]) + pos] = i;
}

@compute @workgroup_size(WG_SIZE)
fn link(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_points {
        return;
    }
    let p = points[i];
    let c = cell(p);
    if !in_range(c) {
        return;
    }
    let t = params.table_size;
    if wid.y == 0u {
        // The point's own voxel: joined to the lead after one test, or, with
        // another tag (or, beyond the rounding the edge allows for, too far
        // from it), tested against every member of its tag.
        let s = aux[i];
        let lead = lead_of(s);
        if lead == i {
            return;
        }
        if close(p, points[lead]) {
            if wid.z == 0u {
                unite(i, lead);
            }
            return;
        }
        let count = atomicLoad(&slots[s]);
        let first = wid.z * CHUNK;
        let base = params.n_points + atomicLoad(&slots[t + s]);
        let last = min(count, first + CHUNK);
        for (var k = first; k < last; k = k + 1u) {
            let j = aux[base + k];
            if j != i && close(p, points[j]) {
                unite(i, j);
            }
        }
        return;
    }
    let nc = c + offset(62u + wid.y);
    if !in_range(nc) {
        return;
    }
    // Skip a cell farther than κr (with room for the cells' rounding).
    let edge = 1.0 / params.inv_edge;
    let lo = params.origin.xyz + vec3<f32>(nc) * edge;
    let gap = max(max(lo - p.xyz, p.xyz - (lo + vec3<f32>(edge))), vec3<f32>(0.0));
    if dot(gap, gap) > params.r2 * 1.01 {
        return;
    }
    let s = lookup(pack(nc));
    if s == 0xffffffffu {
        return;
    }
    let count = atomicLoad(&slots[s]);
    let first = wid.z * CHUNK;
    if first >= count || find(i) == find(lead_of(s)) {
        return;
    }
    // One close point of the tag joins the point to all of that voxel's.
    let base = params.n_points + atomicLoad(&slots[t + s]);
    let last = min(count, first + CHUNK);
    for (var k = first; k < last; k = k + 1u) {
        let j = aux[base + k];
        if close(p, points[j]) {
            unite(i, j);
            return;
        }
    }
}

@compute @workgroup_size(WG_SIZE)
fn compress(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let r = find(i);
    atomicStore(&uf[i], r); // parent → root: still a valid forest for concurrent finds
    atomicAdd(&uf[params.n_points + r], 1u);
}
