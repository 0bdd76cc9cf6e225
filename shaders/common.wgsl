//! common.wgsl: WGSL shared by every kernel, pulled in with `#import common`.
//! Keep `WG_SIZE` in sync with `src/gpu/context.rs::WG_SIZE`.

/// Invocations per workgroup of every 1-D kernel.
const WG_SIZE: u32 = 256u;

/// Linear item index of a 1-D kernel dispatched as a 2-D grid of workgroups
/// (x at most 65,535 groups, y rows of them; see `dispatch_1d` on the host).
fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG_SIZE;
}

/// lowbias32 integer hash (keep in sync with `src/rng.rs::hash_u32`).
fn hash_u32(v: u32) -> u32 {
    var x = v;
    x = x ^ (x >> 16u);
    x = x * 0x7feb352du;
    x = x ^ (x >> 15u);
    x = x * 0x846ca68bu;
    x = x ^ (x >> 16u);
    return x;
}

/// Counter-based draw of (seed, a, b) (keep in sync with `src/rng.rs::hash3`).
fn hash3(seed: u32, a: u32, b: u32) -> u32 {
    return hash_u32(seed ^ hash_u32(a ^ hash_u32(b + 0x9e3779b9u)));
}

/// A plane in point-normal form (keep in sync with src/layout.rs::Hypothesis):
/// p is an inlier when (n·(p − p0))² ≤ t2nn.
struct Hypothesis {
    n: vec3<f32>,
    valid: u32,
    p0: vec3<f32>,
    t2nn: f32,
    cost_scale: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

/// Order-preserving u32 of an f32 (keep in sync with src/cpu/cp_filter.rs::encode):
/// atomicMin / atomicMax on it order floats.
fn encode(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    if (b & 0x80000000u) != 0u {
        return ~b;
    }
    return b | 0x80000000u;
}

fn decode(u: u32) -> f32 {
    if (u & 0x80000000u) != 0u {
        return bitcast<f32>(u & 0x7fffffffu);
    }
    return bitcast<f32>(~u);
}

/// How far RGB pixel `q` lies from box `r`'s centre across the image
/// (|q.x − centre x|), when `r` grown by `m` holds it; −1 when it does not
/// (boxes with x1 < x0 or y1 < y0 hold nothing). The box tag's step
/// (src/cpu/mask_warp.rs::tag), shared by mask_warp and residual.
fn box_distance(r: vec4<f32>, q: vec2<f32>, m: f32) -> f32 {
    if r.z >= r.x && r.w >= r.y && q.x >= r.x - m && q.x <= r.z + m && q.y >= r.y - m && q.y <= r.w + m {
        return abs(q.x - 0.5 * (r.x + r.z));
    }
    return -1.0;
}
