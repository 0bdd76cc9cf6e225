//! plane_solve: RANSAC's decisions on the GPU, so the soil plane never leaves
//! the device inside a frame (thesis section 3.3.5: consensus ψ6, then the
//! least-squares refinement of the winner m̂ on its inliers, eq. 3.33's
//! inlier test). Entry points, in order within one submission:
//!   args   — the scoring grid of ransac_score as indirect-dispatch arguments
//!            (the valid-point count is only known on the GPU)
//!   start  — consensus test of ransac_score's winner (≥ 3 inliers and at
//!            least ψ6 of the scored points); arms the refinement
//!   solve  — one workgroup: sum plane_fit's partials (a fixed tree, f32),
//!            covariance about the centroid, cyclic Jacobi 3x3 eigen-solve,
//!            the normal of the smallest eigenvalue; on success the plane and
//!            its Hypothesis for the next plane_fit round; run once a round
//!   finish — the final plane's inlier count
//! A frame with no plane leaves the sentinel (0, 0, 0, -1) in `state.plane`:
//! every point is then below it and later stages keep nothing.
//! In f32 where the CPU backend's solve (src/cpu/plane_fit.rs) is f64; the
//! CPU twin of this file (src/cpu/plane_solve.rs) does the same f32
//! operations in the same order.
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform PlaneSolveParams (n_points patched on the GPU)
//!   @binding(1) best: array<u32> (ransac_score: index or 0xffffffff, count, cost)
//!   @binding(2) partials: array<Moments> (plane_fit, one per 256 points)
//!   @binding(3) plane: array<Hypothesis> (plane[0]: plane_fit's input)
//!   @binding(4) state: PlaneState (written)
//!   @binding(5) args: array<u32> (written: ransac_score's x, y, z groups)
#import common
#import ransac_common
#import plane_state

// Keep in sync with src/layout.rs::PlaneSolveParams (PlaneState: plane_state, Moments: ransac_common).
struct PlaneSolveParams {
    n_points: u32,
    n_samples: u32,
    n_hypotheses: u32,
    threshold: f32,
    min_inlier_fraction: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}



@group(0) @binding(0) var<uniform> params: PlaneSolveParams;
@group(0) @binding(1) var<storage, read> best: array<u32>;
@group(0) @binding(2) var<storage, read> partials: array<Moments>;
@group(0) @binding(3) var<storage, read_write> plane: array<Hypothesis>;
@group(0) @binding(4) var<storage, read_write> state: PlaneState;
@group(0) @binding(5) var<storage, read_write> args: array<u32>;

fn scored_points() -> u32 {
    if params.n_samples == 0u || params.n_samples >= params.n_points {
        return params.n_points;
    }
    return params.n_samples;
}

@compute @workgroup_size(1)
fn args_main() {
    args[0] = (scored_points() + WG_SIZE * SCORE_PER - 1u) / (WG_SIZE * SCORE_PER);
    args[1] = select(params.n_hypotheses, 0u, params.n_points < 3u);
    args[2] = 1u;
}

@compute @workgroup_size(1)
fn start() {
    let count = best[1];
    let scored = scored_points();
    let ok = best[0] != 0xffffffffu && count >= 3u && f32(count) >= params.min_inlier_fraction * f32(scored);
    state.plane = vec4<f32>(0.0, 0.0, 0.0, -1.0);
    state.has_plane = 0u;
    state.running = select(0u, 1u, ok);
    state.inliers = 0u;
    state.hypothesis_inliers = count;
}

var<workgroup> acc: array<array<f32, 9>, 256>;
var<workgroup> cnt: array<u32, 256>;

/// Sum the partials of `params.n_points` points into acc[0] / cnt[0]:
/// thread l adds partials l, l + 256, … in order, then a halving tree.
fn reduce(l: u32) {
    let parts = (params.n_points + WG_SIZE - 1u) / WG_SIZE;
    var v: array<f32, 9>;
    for (var k = 0u; k < 9u; k = k + 1u) {
        v[k] = 0.0;
    }
    var c = 0u;
    for (var j = l; j < parts; j = j + WG_SIZE) {
        let m = partials[j];
        c = c + m.count;
        v[0] = v[0] + m.sx;
        v[1] = v[1] + m.sy;
        v[2] = v[2] + m.sz;
        v[3] = v[3] + m.sxx;
        v[4] = v[4] + m.sxy;
        v[5] = v[5] + m.sxz;
        v[6] = v[6] + m.syy;
        v[7] = v[7] + m.syz;
        v[8] = v[8] + m.szz;
    }
    acc[l] = v;
    cnt[l] = c;
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if l < off {
            for (var k = 0u; k < 9u; k = k + 1u) {
                acc[l][k] = acc[l][k] + acc[l + off][k];
            }
            cnt[l] = cnt[l] + cnt[l + off];
        }
    }
    workgroupBarrier();
}

/// Eigenvalues and eigenvectors (columns of v) of a symmetric 3x3 matrix by
/// cyclic Jacobi rotations, at most 50 sweeps (keep in sync with the twin).
fn jacobi(m: mat3x3<f32>) -> array<vec4<f32>, 3> {
    var a = array<array<f32, 3>, 3>(
        array<f32, 3>(m[0][0], m[0][1], m[0][2]),
        array<f32, 3>(m[1][0], m[1][1], m[1][2]),
        array<f32, 3>(m[2][0], m[2][1], m[2][2]),
    );
    var v = array<array<f32, 3>, 3>(
        array<f32, 3>(1.0, 0.0, 0.0),
        array<f32, 3>(0.0, 1.0, 0.0),
        array<f32, 3>(0.0, 0.0, 1.0),
    );
    for (var sweep = 0u; sweep < 50u; sweep = sweep + 1u) {
        let off = abs(a[0][1]) + abs(a[0][2]) + abs(a[1][2]);
        if off < 1e-30 {
            break;
        }
        for (var p = 0u; p < 2u; p = p + 1u) {
            for (var q = p + 1u; q < 3u; q = q + 1u) {
                if abs(a[p][q]) < 1e-30 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                var t = sign(theta) / (abs(theta) + sqrt(theta * theta + 1.0));
                if theta == 0.0 {
                    t = 1.0;
                }
                let c = 1.0 / sqrt(t * t + 1.0);
                let s = t * c;
                for (var k = 0u; k < 3u; k = k + 1u) {
                    let akp = a[k][p];
                    let akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (var k = 0u; k < 3u; k = k + 1u) {
                    let apk = a[p][k];
                    let aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (var k = 0u; k < 3u; k = k + 1u) {
                    let vp = v[k][p];
                    let vq = v[k][q];
                    v[k][p] = c * vp - s * vq;
                    v[k][q] = s * vp + c * vq;
                }
            }
        }
    }
    // Column i of v with its eigenvalue in w.
    return array<vec4<f32>, 3>(
        vec4<f32>(v[0][0], v[1][0], v[2][0], a[0][0]),
        vec4<f32>(v[0][1], v[1][1], v[2][1], a[1][1]),
        vec4<f32>(v[0][2], v[1][2], v[2][2], a[2][2]),
    );
}

@compute @workgroup_size(WG_SIZE)
fn solve(@builtin(local_invocation_id) lid: vec3<u32>) {
    reduce(lid.x);
    if lid.x != 0u || state.running == 0u {
        return;
    }
    let count = cnt[0];
    let s = acc[0];
    if count < 3u {
        state.running = 0u;
        return;
    }
    let n = f32(count);
    let c = vec3<f32>(s[0] / n, s[1] / n, s[2] / n);
    let c00 = s[3] / n - c.x * c.x;
    let c01 = s[4] / n - c.x * c.y;
    let c02 = s[5] / n - c.x * c.z;
    let c11 = s[6] / n - c.y * c.y;
    let c12 = s[7] / n - c.y * c.z;
    let c22 = s[8] / n - c.z * c.z;
    let e = jacobi(mat3x3<f32>(c00, c01, c02, c01, c11, c12, c02, c12, c22));
    // Sort ascending by eigenvalue (ties keep column order).
    var lo = 0u;
    var hi = 0u;
    for (var k = 1u; k < 3u; k = k + 1u) {
        if e[k].w < e[lo].w {
            lo = k;
        }
        if e[k].w >= e[hi].w {
            hi = k;
        }
    }
    if lo == hi {
        hi = (lo + 2u) % 3u;
    }
    let mid = 3u - lo - hi;
    let scale = max(abs(e[hi].w), 1e-30);
    let finite = e[0].w == e[0].w && e[1].w == e[1].w && e[2].w == e[2].w
        && abs(e[0].w) < 3e38 && abs(e[1].w) < 3e38 && abs(e[2].w) < 3e38;
    if !(e[mid].w > 1e-6 * scale) || !finite {
        state.running = 0u;
        return;
    }
    let v = e[lo].xyz;
    let nrm = v / sqrt(dot(v, v));
    let h = plane[0];
    let centroid = c + h.p0;
    var pl = vec4<f32>(nrm, -(nrm.x * centroid.x + nrm.y * centroid.y + nrm.z * centroid.z));
    if pl.w < 0.0 {
        pl = -pl;
    }
    state.plane = pl;
    state.has_plane = 1u;
    // Hypothesis::from_plane (src/layout.rs).
    let nn = pl.x * pl.x + pl.y * pl.y + pl.z * pl.z;
    var sc = 0.0;
    if nn > 0.0 {
        sc = -pl.w / nn;
    }
    let t2nn = params.threshold * params.threshold * nn;
    var next: Hypothesis;
    next.n = pl.xyz;
    next.valid = select(0u, 1u, nn > 0.0);
    next.p0 = pl.xyz * sc;
    next.t2nn = t2nn;
    next.cost_scale = select(0.0, 65535.0 / t2nn, t2nn > 0.0);
    next._pad0 = 0u;
    next._pad1 = 0u;
    next._pad2 = 0u;
    plane[0] = next;
}

@compute @workgroup_size(WG_SIZE)
fn finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    reduce(lid.x);
    if lid.x != 0u {
        return;
    }
    if state.has_plane != 0u {
        state.inliers = cnt[0];
    } else {
        state.plane = vec4<f32>(0.0, 0.0, 0.0, -1.0);
    }
    state.running = 0u;
}
