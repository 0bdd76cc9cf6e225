//! mhm_normals: the modified Hyun's method's sample grid and local normals
//! (thesis section 3.3.4, eqs. 3.14-3.31), one invocation per grid sample;
//! k1, k2 from least-squares line fits over windows down the column and
//! along the row (slope numerators only: their common denominator is
//! positive), n = k1 × k2 towards the camera, unnormalised.
//! CPU twin: src/cpu/mhm_normals.rs (same operations, same order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform MhmParams
//!   @binding(1) cloud: array<vec4<f32>> (organised)
//!   @binding(2) normals: array<vec4<f32>> (written; w = 1 valid)
//!   @binding(3) samples: array<vec4<f32>> (written; the grid point)
#import common
#import mhm_common

@group(0) @binding(0) var<uniform> params: MhmParams;
@group(0) @binding(1) var<storage, read> cloud: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> normals: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> samples: array<vec4<f32>>;

struct Dir {
    ok: bool,
    d: vec3<f32>,
}

/// Slope numerators of x, y, z against q over the valid points of a window
/// starting at pixel `start`, `n_q` points, `step` pixels apart.
fn direction(start: u32, step: u32, n_q: u32) -> Dir {
    var c = 0.0;
    var sq = 0.0;
    var sqq = 0.0;
    var s = vec3<f32>(0.0);
    var qs = vec3<f32>(0.0);
    for (var q = 0u; q < n_q; q = q + 1u) {
        let p = cloud[start + q * step];
        if p.w <= 0.0 {
            continue;
        }
        let qf = f32(q);
        c = c + 1.0;
        sq = sq + qf;
        sqq = sqq + qf * qf;
        s = vec3<f32>(s.x + p.x, s.y + p.y, s.z + p.z);
        qs = vec3<f32>(qs.x + qf * p.x, qs.y + qf * p.y, qs.z + qf * p.z);
    }
    let den = c * sqq - sq * sq;
    var r: Dir;
    r.ok = !(c < f32(params.min_points) || den <= 0.0);
    r.d = vec3<f32>(c * qs.x - sq * s.x, c * qs.y - sq * s.y, c * qs.z - sq * s.z);
    return r;
}

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_index(gid, nwg);
    if k >= params.n_cols * params.n_rows {
        return;
    }
    let w = params.width;
    let j1 = (k % params.n_cols) * params.alpha;
    let i1 = (k / params.n_cols) * params.beta;
    let s = cloud[i1 * w + j1];
    if s.w <= 0.0 {
        normals[k] = vec4<f32>(0.0);
        samples[k] = vec4<f32>(0.0);
        return;
    }
    samples[k] = s;
    normals[k] = vec4<f32>(0.0);
    let rows = min(params.win_rows + 1u, params.height - i1);
    let cols = min(params.win_cols + 1u, w - j1);
    let a = direction(i1 * w + j1, w, rows);
    let b = direction(i1 * w + j1, 1u, cols);
    if !a.ok || !b.ok {
        return;
    }
    var n = vec3<f32>(
        a.d.y * b.d.z - a.d.z * b.d.y,
        a.d.z * b.d.x - a.d.x * b.d.z,
        a.d.x * b.d.y - a.d.y * b.d.x,
    );
    let nn = n.x * n.x + n.y * n.y + n.z * n.z;
    if !(nn > 0.0) {
        return;
    }
    if n.x * s.x + n.y * s.y + n.z * s.z > 0.0 {
        n = -n;
    }
    normals[k] = vec4<f32>(n, 1.0);
}
