//! spear_model: spear models of every cluster at once (thesis section 3.6.1):
//! one workgroup per cluster. The workgroup's 256 threads stride over the
//! points (i = thread, thread + 256, …), keep those of their cluster, and
//! reduce in workgroup memory — a fixed tree, so the float sums come out the
//! same run after run — first the cluster's height extent, then per band
//! the centroid q, then per band the width across the view direction. Thread
//! 0 then applies the surface correction (π/4 of half the median band
//! width, along each band's view direction), fits the base line through the
//! lowest `base_fit_bands` centroids (2: the thesis' q1 → q0; its slope
//! shrunk towards upright by the lean prior's ridge) and extends it
//! to the soil plane for the base point, lifts the top band's centroid to the
//! highest point for the top, and takes the length from base to top.
//! CPU twin: src/cpu/spear_model.rs (the same threads, tree and order).
//!
//! Bindings (= host bind-group order = CPU argument order):
//!   @binding(0) params: uniform SpearModelParams
//!   @binding(1) points: array<vec4<f32>>
//!   @binding(2) labels: array<u32> (cluster of each point; others ignored)
//!   @binding(3) spears: array<SpearOut> (written, one per cluster)
#import common

const MAX_BANDS: u32 = 16u;

// Keep in sync with src/layout.rs::SpearModelParams and SpearOut.
struct SpearModelParams {
    plane: vec4<f32>,
    n_points: u32,
    n_clusters: u32,
    n_bands: u32,
    surface_correction: u32,
    max_base_height: f32,
    base_fit_bands: u32,
    max_lean_tan: f32,
    lean_lambda_1m: f32,
}

struct SpearOut {
    base: vec4<f32>,
    top: vec4<f32>,
    length: f32,
    z_height: f32,
    n_points: u32,
    /// 1: a model; 2: a fragment's (lowest point above max_base_height); 0: none.
    valid: u32,
    /// Non-empty bands (the entries of `widths` that hold a width).
    n_widths: u32,
    /// Height of the lowest point above the soil.
    bottom: f32,
    _pad1: u32,
    _pad2: u32,
    widths: array<vec4<f32>, 4>,
}

@group(0) @binding(0) var<uniform> params: SpearModelParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read_write> spears: array<SpearOut>;

var<workgroup> red: array<vec4<f32>, 256>;
var<workgroup> q: array<vec4<f32>, 16>;
var<workgroup> across: array<vec4<f32>, 16>;
var<workgroup> span: array<vec2<f32>, 16>;
var<workgroup> view: array<vec4<f32>, 16>;
var<workgroup> ext: vec2<f32>;

fn height(p: vec4<f32>) -> f32 {
    let n = params.plane;
    return n.x * p.x + n.y * p.y + n.z * p.z + n.w;
}

/// Tree-reduce red[] by `op` (0 sum, 1 (min x, max y)) into red[0].
fn reduce(l: u32, op: u32) {
    for (var off = WG_SIZE / 2u; off > 0u; off = off / 2u) {
        workgroupBarrier();
        if l < off {
            let a = red[l];
            let b = red[l + off];
            if op == 0u {
                red[l] = a + b;
            } else {
                red[l] = vec4<f32>(min(a.x, b.x), max(a.y, b.y), 0.0, 0.0);
            }
        }
    }
    workgroupBarrier();
}

fn band_of(h: f32) -> u32 {
    let step = (ext.y - ext.x) / f32(params.n_bands);
    return min(u32((h - ext.x) / step), params.n_bands - 1u);
}

@compute @workgroup_size(WG_SIZE)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let c = wid.x;
    let l = lid.x;
    let nb = min(params.n_bands, MAX_BANDS);
    // Extent of heights, and the point count.
    var lo = 3.0e38;
    var hi = -3.0e38;
    var count = 0.0;
    for (var i = l; i < params.n_points; i = i + WG_SIZE) {
        if labels[i] == c {
            let h = height(points[i]);
            lo = min(lo, h);
            hi = max(hi, h);
            count = count + 1.0;
        }
    }
    red[l] = vec4<f32>(lo, hi, 0.0, 0.0);
    reduce(l, 1u);
    if l == 0u {
        ext = red[0].xy;
    }
    workgroupBarrier();
    red[l] = vec4<f32>(count, 0.0, 0.0, 0.0);
    reduce(l, 0u);
    let total = red[0].x;
    workgroupBarrier();
    // Fragments are modelled too, and flagged: the CPU joins each to the
    // spear it continues or drops it.
    let valid = total > 0.0 && ext.y > ext.x;
    // Band centroids: sums (x, y, z, count) per band.
    for (var b = 0u; b < nb; b = b + 1u) {
        var s = vec4<f32>(0.0);
        if valid {
            for (var i = l; i < params.n_points; i = i + WG_SIZE) {
                if labels[i] == c {
                    let p = points[i];
                    if band_of(height(p)) == b {
                        s = s + vec4<f32>(p.xyz, 1.0);
                    }
                }
            }
        }
        red[l] = s;
        reduce(l, 0u);
        if l == 0u {
            q[b] = red[0];
        }
        workgroupBarrier();
    }
    // The direction across the view in each band's plane.
    if l < nb {
        let s = q[l];
        if s.w > 0.0 {
            let cen = s.xyz / s.w;
            let n = params.plane.xyz;
            var v = cen - n * dot(cen, n);
            let vl = length(v);
            if vl > 0.0 {
                v = v / vl;
            } else {
                v = vec3<f32>(1.0, 0.0, 0.0);
            }
            across[l] = vec4<f32>(normalize(cross(n, v)), 0.0);
            q[l] = vec4<f32>(cen, s.w);
            view[l] = vec4<f32>(v, 0.0);
        }
    }
    workgroupBarrier();
    // Widths: min and max of p · across per band.
    for (var b = 0u; b < nb; b = b + 1u) {
        var a0 = 3.0e38;
        var a1 = -3.0e38;
        if valid && q[b].w > 0.0 {
            for (var i = l; i < params.n_points; i = i + WG_SIZE) {
                if labels[i] == c {
                    let p = points[i];
                    if band_of(height(p)) == b {
                        let t = dot(p.xyz, across[b].xyz);
                        a0 = min(a0, t);
                        a1 = max(a1, t);
                    }
                }
            }
        }
        red[l] = vec4<f32>(a0, a1, 0.0, 0.0);
        reduce(l, 1u);
        if l == 0u {
            span[b] = red[0].xy;
        }
        workgroupBarrier();
    }
    if l != 0u {
        return;
    }
    var out: SpearOut;
    out.valid = 0u;
    out.n_widths = 0u;
    out.bottom = ext.x;
    out._pad1 = 0u;
    out._pad2 = 0u;
    out.n_points = u32(total);
    out.length = 0.0;
    out.z_height = 0.0;
    out.base = vec4<f32>(0.0);
    out.top = vec4<f32>(0.0);
    for (var k = 0u; k < 4u; k = k + 1u) {
        out.widths[k] = vec4<f32>(0.0);
    }
    if !valid {
        spears[c] = out;
        return;
    }
    let n = params.plane.xyz;
    var pts: array<vec3<f32>, 16>;
    var dirs: array<vec3<f32>, 16>;
    var ws: array<f32, 16>;
    var m = 0u;
    for (var b = 0u; b < nb; b = b + 1u) {
        if q[b].w > 0.0 {
            let w = span[b].y - span[b].x;
            out.widths[m / 4u][m % 4u] = w;
            ws[m] = w;
            pts[m] = q[b].xyz;
            dirs[m] = view[b].xyz;
            m = m + 1u;
        }
    }
    if params.surface_correction != 0u {
        // One width for every band: the median by rank, the (m/2)-th smallest.
        var wm = 0.0;
        let h = m / 2u;
        for (var j = 0u; j < m; j = j + 1u) {
            var less = 0u;
            var leq = 0u;
            for (var i = 0u; i < m; i = i + 1u) {
                less = less + select(0u, 1u, ws[i] < ws[j]);
                leq = leq + select(0u, 1u, ws[i] <= ws[j]);
            }
            if less <= h && h < leq {
                wm = ws[j];
                break;
            }
        }
        let r = 0.7853982 * wm / 2.0; // π/4, the same f32 as Rust's FRAC_PI_4
        for (var j = 0u; j < m; j = j + 1u) {
            pts[j] = pts[j] + dirs[j] * r;
        }
    }
    let q0 = pts[0];
    // The base line: least squares c(h) = cm + (h - hm) slope through the
    // lowest k centroids (k = 2: the thesis' q1 → q0), extended to h = 0;
    // dropped straight down from q0 when it leans more than max_lean_tan.
    var base = q0 - n * height(vec4<f32>(q0, 1.0));
    let k = min(max(params.base_fit_bands, 2u), m);
    if m >= 2u {
        var hm = 0.0;
        var cm = vec3<f32>(0.0);
        for (var j = 0u; j < k; j = j + 1u) {
            hm = hm + height(vec4<f32>(pts[j], 1.0));
            cm = cm + pts[j];
        }
        hm = hm / f32(k);
        cm = cm / f32(k);
        var num = vec3<f32>(0.0);
        var den = 0.0;
        for (var j = 0u; j < k; j = j + 1u) {
            let dh = height(vec4<f32>(pts[j], 1.0)) - hm;
            num = num + (pts[j] - cm) * dh;
            den = den + dh * dh;
        }
        if den > 1e-12 {
            // The lean prior's ridge: lean_lambda_1m z³ / (points per band).
            let z = max(q0.z, 0.0);
            let ridge = params.lean_lambda_1m * z * z * z * f32(m) / max(total, 1.0);
            let slope = num / (den + ridge);
            let sn = dot(slope, n);
            let lean = length(slope - n * sn) / max(abs(sn), 1e-12);
            if lean <= params.max_lean_tan {
                base = cm - slope * hm;
            }
        }
    }
    base = base - n * height(vec4<f32>(base, 1.0));
    let qt = pts[m - 1u];
    let top = qt + n * (ext.y - height(vec4<f32>(qt, 1.0)));
    out.base = vec4<f32>(base, 1.0);
    out.top = vec4<f32>(top, 1.0);
    // Base to top in a straight line (not the polyline through the
    // centroids, whose range noise zig-zags it long).
    out.length = length(top - base);
    out.z_height = ext.y;
    out.valid = select(1u, 2u, ext.x > params.max_base_height);
    out.n_widths = m;
    spears[c] = out;
}
