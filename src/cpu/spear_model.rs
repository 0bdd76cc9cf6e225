//! CPU twin of `shaders/spear_model.wgsl`: spear models of every cluster,
//! with the shader's 256 "threads", their strides, its reduction tree and its
//! operation order, in f32 (the f64 reference of one cluster is
//! `spear::spear_model`). Agreement with the GPU: integer counts and the tree
//! sums exactly; directions from square roots to within a few ulps (WGSL's
//! `sqrt`/`normalize` are not correctly rounded everywhere).
//!
//! Argument order = binding order: (params, points, labels, spears).

use glam::{Vec3, Vec4};

use crate::layout::{SpearModelParams, SpearOut};

const WG: usize = 256;
/// Bands a model can have (the shader's MAX_BANDS).
pub const MAX_BANDS: usize = 16;

fn height(q: [f32; 4], p: Vec4) -> f32 {
    q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3]
}

fn tree(mut v: Vec<Vec4>, op: impl Fn(Vec4, Vec4) -> Vec4) -> Vec4 {
    let mut off = WG / 2;
    while off > 0 {
        for l in 0..off {
            v[l] = op(v[l], v[l + off]);
        }
        off /= 2;
    }
    v[0]
}

fn minmax(a: Vec4, b: Vec4) -> Vec4 {
    Vec4::new(a.x.min(b.x), a.y.max(b.y), 0.0, 0.0)
}

/// The ⌊n/2⌋-th smallest of `w` by rank (the shader's `median`): the value
/// with fewer than n/2 smaller entries and more than n/2 not larger.
pub fn median(w: &[f32]) -> f32 {
    let h = w.len() / 2;
    for &x in w {
        let less = w.iter().filter(|&&y| y < x).count();
        let leq = w.iter().filter(|&&y| y <= x).count();
        if less <= h && h < leq {
            return x;
        }
    }
    0.0
}

/// The model of cluster `c` (the shader's `main` for workgroup c).
pub fn model(params: &SpearModelParams, points: &[Vec4], labels: &[u32], c: u32) -> SpearOut {
    let n = (params.n_points as usize).min(points.len());
    let nb = (params.n_bands as usize).min(MAX_BANDS);
    let mine = |l: usize| (l..n).step_by(WG).filter(move |&i| labels[i] == c);
    let red: Vec<Vec4> = (0..WG)
        .map(|l| {
            let (mut lo, mut hi) = (3.0e38f32, -3.0e38f32);
            for i in mine(l) {
                let h = height(params.plane, points[i]);
                lo = lo.min(h);
                hi = hi.max(h);
            }
            Vec4::new(lo, hi, 0.0, 0.0)
        })
        .collect();
    let e = tree(red, minmax);
    let (lo, hi) = (e.x, e.y);
    let total = tree(
        (0..WG)
            .map(|l| Vec4::new(mine(l).count() as f32, 0.0, 0.0, 0.0))
            .collect(),
        |a, b| a + b,
    )
    .x;
    let valid = total > 0.0 && hi > lo;
    let band_of = |h: f32| {
        let step = (hi - lo) / params.n_bands as f32;
        (((h - lo) / step) as u32).min(params.n_bands - 1) as usize
    };
    let mut q = vec![Vec4::ZERO; nb];
    for (b, qb) in q.iter_mut().enumerate() {
        let red = (0..WG)
            .map(|l| {
                let mut s = Vec4::ZERO;
                if valid {
                    for i in mine(l) {
                        let p = points[i];
                        if band_of(height(params.plane, p)) == b {
                            s += Vec4::new(p.x, p.y, p.z, 1.0);
                        }
                    }
                }
                s
            })
            .collect();
        *qb = tree(red, |a, b| a + b);
    }
    let nrm = Vec3::new(params.plane[0], params.plane[1], params.plane[2]);
    let mut across = vec![Vec3::ZERO; nb];
    let mut view = vec![Vec3::ZERO; nb];
    for b in 0..nb {
        if q[b].w > 0.0 {
            let cen = q[b].truncate() / q[b].w;
            let mut v = cen - nrm * cen.dot(nrm);
            let vl = v.length();
            v = if vl > 0.0 { v / vl } else { Vec3::X };
            across[b] = nrm.cross(v).normalize();
            q[b] = cen.extend(q[b].w);
            view[b] = v;
        }
    }
    let mut span = vec![(0f32, 0f32); nb];
    for b in 0..nb {
        let red = (0..WG)
            .map(|l| {
                let (mut a0, mut a1) = (3.0e38f32, -3.0e38f32);
                if valid && q[b].w > 0.0 {
                    for i in mine(l) {
                        let p = points[i];
                        if band_of(height(params.plane, p)) == b {
                            let t = p.truncate().dot(across[b]);
                            a0 = a0.min(t);
                            a1 = a1.max(t);
                        }
                    }
                }
                Vec4::new(a0, a1, 0.0, 0.0)
            })
            .collect();
        let r = tree(red, minmax);
        span[b] = (r.x, r.y);
    }
    let mut out = SpearOut {
        n_points: total as u32,
        bottom: lo,
        ..Default::default()
    };
    if !valid {
        return out;
    }
    let mut pts = Vec::new();
    let mut views = Vec::new();
    for b in 0..nb {
        if q[b].w > 0.0 {
            out.widths[pts.len()] = span[b].1 - span[b].0;
            pts.push(q[b].truncate());
            views.push(view[b]);
        }
    }
    if params.surface_correction != 0 {
        let r = std::f32::consts::FRAC_PI_4 * median(&out.widths[..pts.len()]) / 2.0;
        for (c, v) in pts.iter_mut().zip(&views) {
            *c += *v * r;
        }
    }
    let h3 = |p: Vec3| height(params.plane, p.extend(1.0));
    let q0 = pts[0];
    // The base line: least squares c(h) = cm + (h - hm) slope through the
    // lowest k centroids (k = 2: the thesis' q1 → q0), extended to h = 0;
    // dropped straight down from q0 when it leans more than max_lean_tan.
    let mut base = q0 - nrm * h3(q0);
    let k = (params.base_fit_bands.max(2) as usize).min(pts.len());
    if pts.len() >= 2 {
        let (mut hm, mut cm) = (0.0f32, Vec3::ZERO);
        for p in &pts[..k] {
            hm += h3(*p);
            cm += *p;
        }
        hm /= k as f32;
        cm /= k as f32;
        let (mut num, mut den) = (Vec3::ZERO, 0.0f32);
        for p in &pts[..k] {
            let dh = h3(*p) - hm;
            num += (*p - cm) * dh;
            den += dh * dh;
        }
        if den > 1e-12 {
            // The lean prior's ridge: lean_lambda_1m z³ / (points per band).
            let z = q0.z.max(0.0);
            let ridge = params.lean_lambda_1m * z * z * z * pts.len() as f32 / total.max(1.0);
            let slope = num / (den + ridge);
            let sn = slope.dot(nrm);
            let lean = (slope - nrm * sn).length() / sn.abs().max(1e-12);
            if lean <= params.max_lean_tan {
                base = cm - slope * hm;
            }
        }
    }
    base -= nrm * h3(base);
    let qt = pts[pts.len() - 1];
    let top = qt + nrm * (hi - h3(qt));
    out.base = base.extend(1.0).to_array();
    out.top = top.extend(1.0).to_array();
    out.length = (top - base).length();
    out.z_height = hi;
    out.valid = if lo > params.max_base_height { 2 } else { 1 };
    out.n_widths = pts.len() as u32;
    out
}

/// Every cluster's model.
pub fn spear_model(params: &SpearModelParams, points: &[Vec4], labels: &[u32], spears: &mut [SpearOut]) {
    use rayon::prelude::*;
    spears
        .par_iter_mut()
        .enumerate()
        .for_each(|(c, s)| *s = model(params, points, labels, c as u32));
}
