//! residual: the thesis' early removal of points in one pass (sections 3.3
//! and 3.4, Figure 3.14): a point is kept when it is valid, outside the soil
//! band −below ≤ a x + b y + c z + d ≤ above, above the soil (a x + b y +
//! c z + d > 0), and inside the mask: a CNN box warped into depth space
//! through the homography (`mask` 1, mask_warp's test on the per-pixel table
//! `rgb_of`, eq. 4.7), a per-pixel bit (`mask` 2: the simulator's truth), or
//! everywhere (`mask` 0). With boxes a kept point's w becomes its box tag
//! (`tag`, as mask_warp's), so that the cluster stage keeps boxes apart. Boxes made frames ago (a detector on its own
//! thread) are met where the camera was then: with `shift` on, a point is
//! looked up at the depth pixel it had before the robot moved (`mask_pixel`).
//! The kept points are compacted in pixel order with
//! plane_filter's deterministic three-pass scan, so GPU and CPU lists are
//! the same list. The plane comes from plane_solve on the GPU (copied into
//! the uniform inside the frame's submission).
//! CPU twin: src/cpu/residual.rs. Entry points, in order: count, scan, scatter.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform ResidualParams
//!   @binding(1) points: array<vec4<f32>> (the organised cloud)
//!   @binding(2) rgb_of: array<vec2<f32>> (RGB pixel of each depth pixel; mask 1)
//!   @binding(3) boxes: array<vec4<f32>> (x0, y0, x1, y1 in RGB pixels; mask 1)
//!   @binding(4) bits: array<u32> (bit i % 32 of word i / 32: pixel i kept; mask 2)
//!   @binding(5) out_points: array<vec4<f32>> (written; w = the box tag with mask 1, else 1)
//!   @binding(6) group_counts: array<u32> (scratch, one per workgroup)
//!   @binding(7) total: array<u32> (total[0] = kept points; total[1..4] = indirect
//!               dispatch arguments of a 1-D kernel over them)
#import common
#import compact

// Keep in sync with src/layout.rs::ResidualParams.
struct ResidualParams {
    plane: vec4<f32>,
    below: f32,
    above: f32,
    n_points: u32,
    mask: u32,
    n_boxes: u32,
    margin: f32,
    width: u32,
    height: u32,
    shift: vec4<f32>,
    proj: vec4<f32>,
    dist_k: vec4<f32>,
    dist_p: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: ResidualParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> rgb_of: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read> boxes: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> bits: array<u32>;
@group(0) @binding(5) var<storage, read_write> out_points: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> group_counts: array<u32>;
@group(0) @binding(7) var<storage, read_write> total: array<u32>;

/// The depth pixel point `p` had when the boxes were made: `i` itself, or
/// with `shift` on, p + shift projected through the depth camera (pinhole
/// and Brown-Conrady, as the ray table inverts); 0xffffffff outside the image.
fn mask_pixel(p: vec4<f32>, i: u32) -> u32 {
    if params.shift.w == 0.0 {
        return i;
    }
    let q = p.xyz + params.shift.xyz;
    if !(q.z > 0.0) {
        return 0xffffffffu;
    }
    let x = q.x / q.z;
    let y = q.y / q.z;
    let r2 = x * x + y * y;
    let k = params.dist_k;
    let t = params.dist_p;
    let radial = (1.0 + r2 * (k.x + r2 * (k.y + r2 * k.z))) / (1.0 + r2 * (k.w + r2 * (t.z + r2 * t.w)));
    let xd = x * radial + 2.0 * t.x * x * y + t.y * (r2 + 2.0 * x * x);
    let yd = y * radial + t.x * (r2 + 2.0 * y * y) + 2.0 * t.y * x * y;
    let u = floor(params.proj.x * xd + params.proj.z + 0.5);
    let v = floor(params.proj.y * yd + params.proj.w + 0.5);
    if !(u >= 0.0 && v >= 0.0 && u < f32(params.width) && v < f32(params.height)) {
        return 0xffffffffu;
    }
    return u32(v) * params.width + u32(u);
}

/// 1 + the index of the box (grown by the margin) holding RGB pixel `q`
/// whose centre is nearest across the image, ties to the smaller index; 0
/// when none holds it (src/cpu/mask_warp.rs::tag, as mask_warp.wgsl's `tag`).
fn tag(q: vec2<f32>) -> u32 {
    var t = 0u;
    var best = 3.0e38;
    for (var b = 0u; b < params.n_boxes; b = b + 1u) {
        let d = box_distance(boxes[b], q, params.margin);
        if d >= 0.0 && d < best {
            best = d;
            t = b + 1u;
        }
    }
    return t;
}

/// The w point `p` (pixel `i`) keeps through the mask: 1 (mask 0, or its
/// bit set with mask 2), its box tag (mask 1), or 0 when the mask removes it.
fn mask_w(p: vec4<f32>, i: u32) -> u32 {
    if params.mask == 0u {
        return 1u;
    }
    if params.mask == 2u {
        return select(0u, 1u, (bits[i / 32u] & (1u << (i % 32u))) != 0u);
    }
    let j = mask_pixel(p, i);
    if j == 0xffffffffu {
        return 0u;
    }
    return tag(rgb_of[j]);
}

/// Pixel `i`'s w as written (src/cpu/residual.rs::kept), 0 when removed.
fn kept_w(i: u32) -> u32 {
    if i >= params.n_points {
        return 0u;
    }
    let p = points[i];
    if p.w <= 0.0 {
        return 0u;
    }
    let q = params.plane;
    let s = q.x * p.x + q.y * p.y + q.z * p.z + q.w;
    if (s >= -params.below && s <= params.above) || !(s > 0.0) {
        return 0u;
    }
    return mask_w(p, i);
}

fn keep(i: u32) -> bool {
    return kept_w(i) != 0u;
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
    let w = kept_w(i);
    let k = w != 0u;
    wg_flags[lid.x] = select(0u, 1u, k);
    scan_flags(lid.x);
    if k {
        let dst = group_counts[group_id(wid, nwg)] + wg_flags[lid.x] - 1u;
        out_points[dst] = vec4<f32>(points[i].xyz, f32(w));
    }
}
