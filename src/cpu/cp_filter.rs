//! CPU twin of `shaders/cp_filter.wgsl`: the band-wise closest-point filter
//! over every cluster at once, in f32 with the shader's operations in the
//! shader's order (the f64 reference of one cluster is `spear::cp_filter`).
//!
//! Argument order = binding order: (params, points, labels, keep).

use glam::Vec4;

use crate::layout::{CpFilterParams, MAX_SHIFT_STEPS};

/// Order-preserving u32 of an f32 (the shader's `encode`).
pub fn encode(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

fn height(q: [f32; 4], p: Vec4) -> f32 {
    q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3]
}

/// `keep[i]` = 1 for a point within the threshold of its band's window
/// centre (the pilot point, moved back by the shift steps) and not farther
/// than `depth_trim` x the threshold from its band's mean depth, else 0.
pub fn cp_filter(params: &CpFilterParams, points: &[Vec4], labels: &[u32], keep: &mut [u32]) {
    let (nc, nb) = (params.n_clusters as usize, params.n_bands.max(1) as usize);
    let n = (params.n_points as usize).min(points.len());
    let mut ext = vec![(u32::MAX, 0u32); nc];
    for i in 0..n {
        let c = labels[i] as usize;
        if c < nc {
            let e = encode(height(params.plane, points[i]));
            ext[c] = (ext[c].0.min(e), ext[c].1.max(e));
        }
    }
    let decode = |u: u32| f32::from_bits(if u & 0x8000_0000 != 0 { u & 0x7fff_ffff } else { !u });
    let band_of = |i: usize| -> Option<usize> {
        let c = labels[i] as usize;
        if c >= nc {
            return None;
        }
        let (lo, hi) = (decode(ext[c].0), decode(ext[c].1));
        if !(hi > lo) {
            return None;
        }
        let step = (hi - lo) / nb as f32;
        let b = (((height(params.plane, points[i]) - lo) / step) as u32).min(nb as u32 - 1) as usize;
        Some(c * nb + b)
    };
    let mut pilot = vec![(u32::MAX, u32::MAX); nc * nb];
    for i in 0..n {
        if let Some(k) = band_of(i) {
            let z = encode(points[i].z);
            if z < pilot[k].0 {
                pilot[k] = (z, i as u32);
            }
        }
    }
    let q = params.plane;
    let apart2 = |p: Vec4, pp: Vec4| {
        let d = [p.x - pp.x, p.y - pp.y, p.z - pp.z];
        let dn = d[0] * q[0] + d[1] * q[1] + d[2] * q[2];
        let v = [d[0] - q[0] * dn, d[1] - q[1] * dn, d[2] - q[2] * dn];
        v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    };
    let threshold_at = |z: f32| {
        if params.range_scaled != 0 {
            params.threshold * z.max(1.0)
        } else {
            params.threshold
        }
    };
    // support: the band's points, and those its pilot keeps.
    let mut count = vec![(0u32, 0u32); nc * nb];
    for i in 0..n {
        if let Some(k) = band_of(i) {
            let pp = points[pilot[k].1 as usize];
            let t = threshold_at(pp.z);
            count[k].0 += 1;
            count[k].1 += (apart2(points[i], pp) <= t * t) as u32;
        }
    }
    let trusted = |k: usize| count[k].0 > 0 && count[k].1 as f32 >= params.min_support * count[k].0 as f32;
    // regate, rechoose: a suspect band's pilot near the nearest trusted band's.
    let mut gated = vec![(u32::MAX, u32::MAX); nc * nb];
    for i in 0..n {
        let Some(k) = band_of(i) else { continue };
        if trusted(k) {
            continue;
        }
        let (b, first) = (k % nb, k - k % nb);
        let Some(r) = (1..nb).find_map(|d| {
            if b + d < nb && trusted(first + b + d) {
                Some(first + b + d)
            } else if b >= d && trusted(first + b - d) {
                Some(first + b - d)
            } else {
                None
            }
        }) else {
            continue;
        };
        let rp = points[pilot[r].1 as usize];
        let g = params.gate * threshold_at(rp.z);
        let z = encode(points[i].z);
        if apart2(points[i], rp) <= g * g && z < gated[k].0 {
            gated[k] = (z, i as u32);
        }
    }
    let pilot_of = |k: usize| points[if gated[k].1 != u32::MAX { gated[k].1 } else { pilot[k].1 } as usize];
    // shift_0..: each step's window is the pilot's moved back along its view
    // by the mean depth of the points in the previous step's window.
    let steps = params.shift_steps.min(MAX_SHIFT_STEPS) as usize;
    let mut sums = vec![[(0i32, 0u32); MAX_SHIFT_STEPS as usize]; nc * nb];
    for j in 0..steps {
        for i in 0..n {
            if let Some(k) = band_of(i) {
                let pp = pilot_of(k);
                let t = threshold_at(pp.z);
                if apart2(points[i], window_centre(q, pp, t, &sums[k][..j])) <= t * t {
                    sums[k][j].0 = sums[k][j].0.wrapping_add(quantised_depth(q, points[i], pp, t));
                    sums[k][j].1 += 1;
                }
            }
        }
    }
    for i in 0..n {
        keep[i] = if (labels[i] as usize) >= nc {
            0
        } else {
            match band_of(i) {
                None => 1,
                Some(k) => {
                    let pp = pilot_of(k);
                    let t = threshold_at(pp.z);
                    (apart2(points[i], window_centre(q, pp, t, &sums[k][..steps])) <= t * t) as u32
                }
            }
        };
    }
    if params.depth_trim <= 0.0 {
        return;
    }
    // depth, trim: each band's mean depth behind its pilot, in fixed point.
    let behind = |i: usize, k: usize| {
        let pp = pilot_of(k);
        quantised_depth(params.plane, points[i], pp, threshold_at(pp.z))
    };
    let mut depth = vec![(0i32, 0u32); nc * nb];
    for i in 0..n {
        if keep[i] == 1 {
            if let Some(k) = band_of(i) {
                depth[k].0 = depth[k].0.wrapping_add(behind(i, k));
                depth[k].1 += 1;
            }
        }
    }
    for i in 0..n {
        if keep[i] == 1 {
            if let Some(k) = band_of(i) {
                let mean = depth[k].0 as f32 / depth[k].1 as f32;
                if (behind(i, k) as f32 - mean).abs() > params.depth_trim * DEPTH_UNITS {
                    keep[i] = 0;
                }
            }
        }
    }
}

/// Fixed-point units per threshold of a kept point's depth behind its
/// pilot (the shader's `DEPTH_UNITS`): each shift step moves a window by at
/// most one threshold, so a point in one lies within 1 + `MAX_SHIFT_STEPS`
/// thresholds of the pilot and a band's sum fits an i32 up to 2^31 / (5 x
/// 4096) = 104,857 points.
pub const DEPTH_UNITS: f32 = 4096.0;

/// The pilot `pp`'s view direction in the band plane, unnormalised, and its
/// length; none when the pilot lies on the soil normal through the camera
/// (the shader's `view`).
fn view(q: [f32; 4], pp: Vec4) -> Option<([f32; 3], f32)> {
    let pn = pp.x * q[0] + pp.y * q[1] + pp.z * q[2];
    let v = [pp.x - q[0] * pn, pp.y - q[1] * pn, pp.z - q[2] * pn];
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (len > 0.0).then_some((v, len))
}

/// The centre of a band's window: the pilot `pp` moved back along its view
/// direction in the band plane by the mean of the last step of `sums` that
/// holds a point (quantised depths and counts), or `pp` itself (the shader's
/// `window_centre`).
pub fn window_centre(q: [f32; 4], pp: Vec4, t: f32, sums: &[(i32, u32)]) -> Vec4 {
    let mut s = 0.0f32;
    for &(sum, count) in sums {
        if count > 0 {
            s = sum as f32 / count as f32;
        }
    }
    let Some((v, len)) = view(q, pp) else {
        return pp;
    };
    let f = s / DEPTH_UNITS * t / len;
    Vec4::new(pp.x + v[0] * f, pp.y + v[1] * f, pp.z + v[2] * f, pp.w)
}

/// Depth of `p` behind the pilot `pp` along the pilot's view direction in
/// the band plane (0 when the pilot lies on the soil normal through the
/// camera), in units of `t` / [`DEPTH_UNITS`], rounded (the shader's
/// `quantised_depth`).
pub fn quantised_depth(q: [f32; 4], p: Vec4, pp: Vec4, t: f32) -> i32 {
    let Some((v, len)) = view(q, pp) else {
        return 0;
    };
    let d = ((p.x - pp.x) * v[0] + (p.y - pp.y) * v[1] + (p.z - pp.z) * v[2]) / len;
    (d / t * DEPTH_UNITS + 0.5).floor() as i32
}
