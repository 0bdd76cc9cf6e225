//! cluster_select: what the host used to do between the cluster kernel and
//! the spear kernels, kept on the GPU so a frame is one submission (thesis
//! section 3.6: clusters outside [min, max] points are dropped, PCL's
//! EuclideanClusterExtraction semantics). Entry points, in frame order:
//!   reset     — one invocation: clears `info` (bounds to +inf)
//!   bounds    — the residual points' lowest corner (order-preserving u32
//!               atomics), the voxel grid's origin for `cluster`
//!   origin    — one invocation: decodes it (info.origin as f32 bits) and sizes
//!               cluster's hash table for this frame's points (info.table_slots)
//!   link_args — one invocation: cluster's `link` grid as indirect-dispatch
//!               arguments, from the largest voxel (cluster's stats, copied
//!               into info.largest_voxel and info.out_of_grid by the host's recorded copy)
//!   count, scan, assign — dense cluster ids for the roots whose cluster
//!               size is within [min, max], in root-index order (a
//!               deterministic compaction like plane_filter's); `clusters`
//!               gets (root, size) of each; ids at or past `max_clusters`
//!               are not kept (info.clusters still counts them)
//!   relabel   — labels[i] = the dense id of i's cluster, or 0xffffffff
//!   drop_flying — after cp_filter: labels of flying pixels (keep = 0) → none
//! CPU twin: src/cpu/cluster_select.rs.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform ClusterSelectParams (n_points patched on the GPU)
//!   @binding(1) points: array<vec4<f32>> (the residual points)
//!   @binding(2) uf: array<u32> (cluster's parent | size: after `compress`,
//!               uf[i] is i's root and uf[n + r] root r's cluster size)
//!   @binding(3) group_counts: array<u32> (scratch, one per workgroup)
//!   @binding(4) clusters: array<u32> (written: root, size per kept cluster)
//!   @binding(5) labels: array<u32> (written: dense cluster id per point)
//!   @binding(6) keep: array<u32> (cp_filter's flags; drop_flying only)
//!   @binding(7) info: ClusterInfo (the frame's cluster counters, below)
#import common
#import compact
#import cluster_info

// Keep in sync with src/layout.rs::ClusterSelectParams.
struct ClusterSelectParams {
    n_points: u32,
    min_size: u32,
    max_size: u32,
    max_clusters: u32,
    /// Slots of cluster's hash table as allocated (a power of two).
    table_capacity: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: ClusterSelectParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> uf: array<u32>;
@group(0) @binding(3) var<storage, read_write> group_counts: array<u32>;
@group(0) @binding(4) var<storage, read_write> clusters: array<u32>;
@group(0) @binding(5) var<storage, read_write> labels: array<u32>;
@group(0) @binding(6) var<storage, read> keep: array<u32>;
@group(0) @binding(7) var<storage, read_write> info: ClusterInfo;

/// Members each `link` invocation of `cluster` scans (src/gpu/cluster.rs::CHUNK).
const CHUNK: u32 = 16384u;

@compute @workgroup_size(1)
fn reset() {
    atomicStore(&info.clusters, 0u);
    atomicStore(&info.kept, 0u);
    for (var k = 0u; k < 3u; k = k + 1u) {
        atomicStore(&info.link_args[k], 0u);
        atomicStore(&info.model_args[k], 0u);
        atomicStore(&info.lowest[k], 0xffffffffu);
        atomicStore(&info.origin[k], 0u);
    }
    atomicStore(&info._pad0, 0u);
    atomicStore(&info.table_slots, 0u);
    atomicStore(&info.largest_voxel, 0u);
    atomicStore(&info.out_of_grid, 0u);
    atomicStore(&info._pad1, 0u);
    atomicStore(&info._pad2, 0u);
}

@compute @workgroup_size(WG_SIZE)
fn bounds(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let p = points[i];
    atomicMin(&info.lowest[0], encode(p.x));
    atomicMin(&info.lowest[1], encode(p.y));
    atomicMin(&info.lowest[2], encode(p.z));
}

@compute @workgroup_size(1)
fn origin() {
    for (var k = 0u; k < 3u; k = k + 1u) {
        var o = 0.0;
        if params.n_points > 0u {
            o = decode(atomicLoad(&info.lowest[k]));
        }
        atomicStore(&info.origin[k], bitcast<u32>(o));
    }
    // The hash table this frame uses: twice the points, a power of two, at
    // least 1024 and at most the allocation (cluster's scan walks all of it).
    var t = 1024u;
    for (var k = 0u; k < 32u && t < 2u * params.n_points && t < params.table_capacity; k = k + 1u) {
        t = t * 2u;
    }
    atomicStore(&info.table_slots, min(t, params.table_capacity));
}

@compute @workgroup_size(1)
fn link_args() {
    atomicStore(&info.link_args[0], (params.n_points + WG_SIZE - 1u) / WG_SIZE);
    atomicStore(&info.link_args[1], 63u); // src/gpu/cluster.rs::LINK_OFFSETS
    atomicStore(&info.link_args[2], max((atomicLoad(&info.largest_voxel) + CHUNK - 1u) / CHUNK, 1u));
}

fn is_root(i: u32) -> bool {
    if i >= params.n_points || uf[i] != i {
        return false;
    }
    let s = uf[params.n_points + i];
    return s >= params.min_size && s <= params.max_size;
}

@compute @workgroup_size(WG_SIZE)
fn count(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
         @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    wg_flags[lid.x] = select(0u, 1u, is_root(i));
    scan_flags(lid.x);
    if lid.x == WG_SIZE - 1u {
        group_counts[group_id(wid, nwg)] = wg_flags[lid.x];
    }
}

/// One workgroup: group_counts becomes exclusive offsets; info.clusters the sum.
@compute @workgroup_size(WG_SIZE)
fn scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let n_groups = (params.n_points + WG_SIZE - 1u) / WG_SIZE;
    let per = (n_groups + WG_SIZE - 1u) / WG_SIZE;
    let start = min(lid.x * per, n_groups);
    let end = min(start + per, n_groups);
    var s = 0u;
    for (var g = start; g < end; g = g + 1u) {
        s = s + group_counts[g];
    }
    let r = workgroup_exclusive(lid.x, s);
    var run = r.x; // exclusive prefix of this invocation's chunk
    for (var g = start; g < end; g = g + 1u) {
        let c = group_counts[g];
        group_counts[g] = run;
        run = run + c;
    }
    let total = r.y;
    if lid.x == WG_SIZE - 1u {
        let kept = min(total, params.max_clusters);
        atomicStore(&info.clusters, total);
        atomicStore(&info.kept, kept);
        atomicStore(&info.model_args[0], kept);
        atomicStore(&info.model_args[1], 1u);
        atomicStore(&info.model_args[2], 1u);
    }
}

/// Roots get their dense id (or none); `relabel` then labels their members.
@compute @workgroup_size(WG_SIZE)
fn assign(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
          @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let r = is_root(i);
    wg_flags[lid.x] = select(0u, 1u, r);
    scan_flags(lid.x);
    if i >= params.n_points || uf[i] != i {
        return;
    }
    var id = 0xffffffffu;
    if r {
        let k = group_counts[group_id(wid, nwg)] + wg_flags[lid.x] - 1u;
        if k < params.max_clusters {
            id = k;
            clusters[2u * k] = i;
            clusters[2u * k + 1u] = uf[params.n_points + i];
        }
    }
    labels[i] = id;
}

@compute @workgroup_size(WG_SIZE)
fn relabel(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    let r = uf[i];
    if r != i {
        labels[i] = labels[r];
    }
}

@compute @workgroup_size(WG_SIZE)
fn drop_flying(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_points {
        return;
    }
    if keep[i] == 0u {
        labels[i] = 0xffffffffu;
    }
}
