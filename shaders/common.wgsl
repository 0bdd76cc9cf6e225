//! common.wgsl: WGSL shared by every kernel, pulled in with `#import common`.
//! Keep `WG_SIZE` in sync with `src/gpu/context.rs::WG_SIZE`.

/// Invocations per workgroup of every 1-D kernel.
const WG_SIZE: u32 = 256u;

/// Linear item index of a 1-D kernel dispatched as a 2-D grid of workgroups
/// (x at most 65,535 groups, y rows of them; see `dispatch_1d` on the host).
fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG_SIZE;
}
