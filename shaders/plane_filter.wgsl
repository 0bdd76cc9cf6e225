//! plane_filter: drop the soil band of a plane and compact the remaining
//! valid points into an unorganised list with their pixel indices, in pixel
//! order (a deterministic scan, so the GPU output equals the CPU twin's).
//! `mode` 0 keeps every valid point (RANSAC's input).
//! CPU twin: src/cpu/plane_filter.rs. Three entry points, run in order:
//!   count   — per workgroup of 256 points, how many are kept → group_counts
//!   scan    — one workgroup: exclusive prefix sum of group_counts, total[0]
//!   scatter — each kept point to out[group offset + rank in its group]
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform PlaneFilterParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) out_points: array<vec4<f32>> (written)
//!   @binding(3) out_index: array<u32> (written)
//!   @binding(4) group_counts: array<u32> (scratch, one per workgroup)
//!   @binding(5) total: array<u32> (total[0] = kept points; total[1..4] = indirect
//!               dispatch arguments of a 1-D kernel over them, for later stages)
#import common
#import compact

// Keep in sync with src/layout.rs::PlaneFilterParams.
struct PlaneFilterParams {
    plane: vec4<f32>,
    below: f32,
    above: f32,
    mode: u32,
    n_points: u32,
}

@group(0) @binding(0) var<uniform> params: PlaneFilterParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out_points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> out_index: array<u32>;
@group(0) @binding(4) var<storage, read_write> group_counts: array<u32>;
@group(0) @binding(5) var<storage, read_write> total: array<u32>;

fn keep(i: u32) -> bool {
    if i >= params.n_points {
        return false;
    }
    let p = points[i];
    if p.w <= 0.0 {
        return false;
    }
    if params.mode == 0u {
        return true;
    }
    let q = params.plane;
    let s = q.x * p.x + q.y * p.y + q.z * p.z + q.w;
    return !(s >= -params.below && s <= params.above);
}

@compute @workgroup_size(WG_SIZE)
fn count(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
         @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    wg_flags[lid.x] = select(0u, 1u, keep(i));
    scan_flags(lid.x);
    if lid.x == WG_SIZE - 1u {
        group_counts[group_id(wid, nwg)] = wg_flags[lid.x];
    }
}

/// One workgroup: group_counts becomes exclusive offsets; total[0] the sum.
/// `params.n_points` fixes the number of groups.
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
    let kept = r.y;
    if lid.x == WG_SIZE - 1u {
        total[0] = kept;
        // Indirect-dispatch arguments for a 1-D kernel over the kept points.
        let groups = (kept + WG_SIZE - 1u) / WG_SIZE;
        total[1] = max(groups, 1u);
        total[2] = 1u;
        total[3] = 1u;
    }
}

@compute @workgroup_size(WG_SIZE)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
           @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    let k = keep(i);
    wg_flags[lid.x] = select(0u, 1u, k);
    scan_flags(lid.x);
    if k {
        let dst = group_counts[group_id(wid, nwg)] + wg_flags[lid.x] - 1u;
        out_points[dst] = points[i];
        out_index[dst] = i;
    }
}
