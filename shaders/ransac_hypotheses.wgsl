//! ransac_hypotheses: one plane hypothesis per invocation h from a triplet of
//! points drawn by hash3(seed, h, draw) (thesis eq. 3.32), in the
//! division-free point-normal form of `Hypothesis`; up to 8 draws before a
//! hypothesis is marked degenerate (valid = 0).
//! CPU twin: src/cpu/ransac_hypotheses.rs (same operations, same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform RansacParams
//!   @binding(1) points: array<vec4<f32>> (compacted valid points)
//!   @binding(2) hypotheses: array<Hypothesis> (written)
#import common
#import ransac_common

@group(0) @binding(0) var<uniform> params: RansacParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> hypotheses: array<Hypothesis>;

const MAX_ATTEMPTS: u32 = 8u;

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let h = linear_index(gid, nwg);
    if h >= params.n_hypotheses {
        return;
    }
    var out: Hypothesis;
    out.valid = 0u;
    let n = params.n_points;
    let t = params.threshold;
    if n >= 3u {
        for (var a = 0u; a < MAX_ATTEMPTS; a = a + 1u) {
            let i0 = hash3(params.seed, h, 3u * a) % n;
            let i1 = hash3(params.seed, h, 3u * a + 1u) % n;
            let i2 = hash3(params.seed, h, 3u * a + 2u) % n;
            if i0 == i1 || i1 == i2 || i0 == i2 {
                continue;
            }
            let p0 = points[i0].xyz;
            let p1 = points[i1].xyz;
            let p2 = points[i2].xyz;
            let e1 = vec3<f32>(p1.x - p0.x, p1.y - p0.y, p1.z - p0.z);
            let e2 = vec3<f32>(p2.x - p0.x, p2.y - p0.y, p2.z - p0.z);
            var nv = vec3<f32>(
                e1.y * e2.z - e1.z * e2.y,
                e1.z * e2.x - e1.x * e2.z,
                e1.x * e2.y - e1.y * e2.x,
            );
            let nn = nv.x * nv.x + nv.y * nv.y + nv.z * nv.z;
            let l1 = e1.x * e1.x + e1.y * e1.y + e1.z * e1.z;
            let l2 = e2.x * e2.x + e2.y * e2.y + e2.z * e2.z;
            if !(nn > 1e-6 * l1 * l2) {
                continue;
            }
            let s = nv.x * p0.x + nv.y * p0.y + nv.z * p0.z;
            if s > 0.0 {
                nv = -nv;
            }
            let t2nn = t * t * nn;
            out.n = nv;
            out.valid = 1u;
            out.p0 = p0;
            out.t2nn = t2nn;
            out.cost_scale = 65535.0 / t2nn;
            break;
        }
    }
    hypotheses[h] = out;
}
