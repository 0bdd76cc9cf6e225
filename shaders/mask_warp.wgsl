//! mask_warp: non-asparagus point removal (thesis section 3.5.2): a depth
//! pixel's point is kept when the pixel, mapped into the RGB image by the
//! inverse of the RGB → depth homography H_p (eq. 4.7), falls inside any of
//! the detector's boxes (grown by `margin` pixels), and the point is valid.
//! The gather form: one invocation per depth pixel, no mask rasterised in
//! RGB space. The mapping is a per-pixel table (`rgb_of`, made on the host
//! in f64 once per homography, like the ray table), so the kernel only
//! compares numbers and GPU and CPU agree exactly. Boxes with x1 < x0 or
//! y1 < y0 hold nothing; pixels the homography sends behind the RGB camera
//! carry (-1e30, -1e30) and are never inside. A kept point's w is its box
//! tag (`tag`): the cluster stage links only points of one tag, so a
//! cluster never spans two of the detector's boxes.
//! CPU twin: src/cpu/mask_warp.rs.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform MaskWarpParams
//!   @binding(1) rgb_of: array<vec2<f32>> (RGB pixel of each depth pixel)
//!   @binding(2) boxes: array<vec4<f32>> (x0, y0, x1, y1 in RGB pixels)
//!   @binding(3) points: array<vec4<f32>> (the organised cloud)
//!   @binding(4) out: array<vec4<f32>> (kept points, w = box tag; zero elsewhere)
#import common

// Keep in sync with src/layout.rs::MaskWarpParams.
struct MaskWarpParams {
    n_pixels: u32,
    n_boxes: u32,
    margin: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> params: MaskWarpParams;
@group(0) @binding(1) var<storage, read> rgb_of: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read> boxes: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> out: array<vec4<f32>>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.n_pixels {
        return;
    }
    let p = points[i];
    var t = 0u;
    if p.w != 0.0 {
        t = tag(rgb_of[i]);
    }
    if t != 0u {
        out[i] = vec4<f32>(p.xyz, f32(t));
    } else {
        out[i] = vec4<f32>(0.0);
    }
}

/// 1 + the index of the box (grown by the margin) holding RGB pixel `q`
/// whose centre is nearest across the image, ties to the smaller index; 0
/// when none holds it (src/cpu/mask_warp.rs::tag, as residual.wgsl's `tag`).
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
