//! mhm_group: MHM's grouping (thesis eqs. 3.7-3.8): for every candidate
//! sample, how many samples have a parallel normal (ψ1) and lie on its
//! plane (ψ2). Grid: x over candidates (256 per workgroup), y over chunks of
//! 4096 members, so no invocation loops more than 4096 times (lavapipe stops
//! loops at 65,535); counts add up with integer atomics.
//! CPU twin: src/cpu/mhm_group.rs (same tests, same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform MhmParams
//!   @binding(1) normals: array<vec4<f32>>
//!   @binding(2) samples: array<vec4<f32>>
//!   @binding(3) counts: array<atomic<u32>> (zeroed by the host)
#import common
#import mhm_common

@group(0) @binding(0) var<uniform> params: MhmParams;
@group(0) @binding(1) var<storage, read> normals: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

/// Members tested per invocation (keep in sync with src/gpu/mhm_group.rs::CHUNK).
const CHUNK: u32 = 4096u;

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let n = params.n_cols * params.n_rows;
    let c = gid.x;
    if c >= n {
        return;
    }
    let nc = normals[c];
    if nc.w <= 0.0 {
        return;
    }
    let sc = samples[c];
    let start = wid.y * CHUNK;
    let end = min(start + CHUNK, n);
    var count = 0u;
    for (var m = start; m < end; m = m + 1u) {
        if mhm_is_member(params, nc, sc, normals[m], samples[m]) {
            count = count + 1u;
        }
    }
    atomicAdd(&counts[c], count);
}
