//! mask_warp: non-asparagus point removal (thesis section 3.5.2): a depth
//! pixel's point is kept when the pixel, mapped into the RGB image by the
//! inverse of the RGB → depth homography H_p (eq. 4.7), falls inside any of
//! the detector's boxes (grown by `margin` pixels), and the point is valid.
//! The gather form: one invocation per depth pixel, no mask rasterised in
//! RGB space. The mapping is a per-pixel table (`rgb_of`, made on the host
//! in f64 once per homography, like the ray table), so the kernel only
//! compares numbers and GPU and CPU agree exactly. Boxes with x1 < x0 or
//! y1 < y0 hold nothing; pixels the homography sends behind the RGB camera
//! carry (-1e30, -1e30) and are never inside.
//! CPU twin: src/cpu/mask_warp.rs.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform MaskWarpParams
//!   @binding(1) rgb_of: array<vec2<f32>> (RGB pixel of each depth pixel)
//!   @binding(2) boxes: array<vec4<f32>> (x0, y0, x1, y1 in RGB pixels)
//!   @binding(3) points: array<vec4<f32>> (the organised cloud)
//!   @binding(4) out: array<vec4<f32>> (kept points; zero elsewhere)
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
    let q = rgb_of[i];
    var keep = false;
    if p.w != 0.0 {
        for (var b = 0u; b < params.n_boxes; b = b + 1u) {
            let r = boxes[b];
            if r.z >= r.x && r.w >= r.y
                && q.x >= r.x - params.margin && q.x <= r.z + params.margin
                && q.y >= r.y - params.margin && q.y <= r.w + params.margin {
                keep = true;
                break;
            }
        }
    }
    if keep {
        out[i] = p;
    } else {
        out[i] = vec4<f32>(0.0);
    }
}
