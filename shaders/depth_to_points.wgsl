//! depth_to_points: 16-bit depth image → organised cloud of vec4 (x, y, z, w),
//! w = 1 valid, 0 invalid (xyz = 0). Thesis eq. 3.1 through a per-pixel ray
//! table (undistorted x/z, y/z, 1, valid) computed once per calibration on the
//! host, so the only maths here is z = d * depth_scale and p = ray * z.
//! CPU twin: src/cpu/depth_to_points.rs (same operations in the same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform DepthToPointsParams
//!   @binding(1) depth:  array<u32>, two u16 samples per word, low half first
//!   @binding(2) rays:   array<vec4<f32>>, one per pixel
//!   @binding(3) points: array<vec4<f32>>, one per pixel (written)
#import common

// Keep in sync with src/layout.rs::DepthToPointsParams.
struct DepthToPointsParams {
    width: u32,
    height: u32,
    crop_enabled: u32,
    _pad0: u32,
    depth_scale: f32,
    z_min: f32,
    z_max: f32,
    _pad1: f32,
    bed_row0: vec4<f32>,
    bed_row1: vec4<f32>,
    bed_row2: vec4<f32>,
    crop_min: vec4<f32>,
    crop_max: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: DepthToPointsParams;
@group(0) @binding(1) var<storage, read> depth: array<u32>;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> points: array<vec4<f32>>;

/// Row `r` of the camera → bed transform applied to camera point `p`,
/// summed left to right as the CPU twin does.
fn bed_coord(r: vec4<f32>, p: vec3<f32>) -> f32 {
    return r.x * p.x + r.y * p.y + r.z * p.z + r.w;
}

fn inside_crop(p: vec3<f32>) -> bool {
    let b = vec3<f32>(bed_coord(params.bed_row0, p), bed_coord(params.bed_row1, p), bed_coord(params.bed_row2, p));
    return all(b >= params.crop_min.xyz) && all(b <= params.crop_max.xyz);
}

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if i >= params.width * params.height {
        return;
    }
    let d = (depth[i >> 1u] >> ((i & 1u) * 16u)) & 0xffffu;
    let ray = rays[i];
    let z = f32(d) * params.depth_scale;
    let p = vec3<f32>(ray.x * z, ray.y * z, ray.z * z);
    var valid = d != 0u && ray.w > 0.0 && z >= params.z_min && z <= params.z_max;
    if valid && params.crop_enabled != 0u {
        valid = inside_crop(p);
    }
    if valid {
        points[i] = vec4<f32>(p, 1.0);
    } else {
        points[i] = vec4<f32>(0.0);
    }
}
