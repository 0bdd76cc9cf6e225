//! CPU twin of `shaders/plane_filter.wgsl`: drop the soil band around a plane
//! and compact what is left into an unorganised list with pixel indices, in
//! pixel order (thesis section 3.3: the soil is removed before clustering).
//! With `mode` 0 it only compacts the valid points (RANSAC's input).
//!
//! Argument order = binding order: (params, points, out_points, out_index).

use glam::Vec4;
use rayon::prelude::*;

use crate::layout::PlaneFilterParams;

/// The shader's keep test: valid, and (mode 1) outside −below ≤ a x + b y + c z + d ≤ above.
#[inline]
pub fn keep(params: &PlaneFilterParams, p: Vec4) -> bool {
    if p.w <= 0.0 {
        return false;
    }
    if params.mode == 0 {
        return true;
    }
    let q = params.plane;
    let s = q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3];
    !(s >= -params.below && s <= params.above)
}

/// [`keep`] in mode 1 of four points at once, as bits (bit j: `ps[j]`):
/// the same f32 operations in the same order, four lanes wide, so that the
/// soil, most of a frame, costs no branch per point.
#[inline]
pub fn outside_band4(params: &PlaneFilterParams, ps: [Vec4; 4]) -> u32 {
    let c = glam::Mat4::from_cols(ps[0], ps[1], ps[2], ps[3]).transpose();
    let invalid = c.w_axis.cmple(Vec4::ZERO).bitmask();
    outside_band_xyz(params, c.x_axis, c.y_axis, c.z_axis) & !invalid
}

/// The band half of [`outside_band4`], of four valid points given as x, y
/// and z lanes.
#[inline]
fn outside_band_xyz(params: &PlaneFilterParams, x: Vec4, y: Vec4, z: Vec4) -> u32 {
    let q = params.plane.map(Vec4::splat);
    let s = x * q[0] + y * q[1] + z * q[2] + q[3];
    let inside = s.cmpge(Vec4::splat(-params.below)) & s.cmple(Vec4::splat(params.above));
    !inside.bitmask() & 0b1111
}

/// `f(k, q[k])` for each set bit k of `bits` (four points), in order.
#[inline]
fn visit_bits(mut bits: u32, at: usize, q: impl Fn(usize) -> Vec4, f: &mut impl FnMut(usize, Vec4)) {
    if bits == 0b1111 {
        // All four (inside an object): no walk over the bits.
        for j in 0..4 {
            f(at + j, q(j));
        }
        return;
    }
    while bits != 0 {
        let j = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        f(at + j, q(j));
    }
}

/// `f(k, points[k])` for every point [`keep`] keeps in mode 1, in order:
/// four at a time through [`outside_band4`], the last few padded with
/// invalid points.
#[inline]
pub fn for_each_outside_band(params: &PlaneFilterParams, points: &[Vec4], mut f: impl FnMut(usize, Vec4)) {
    let quads = points.chunks_exact(4);
    let tail = quads.remainder();
    for (g, q) in quads.enumerate() {
        let q = [q[0], q[1], q[2], q[3]];
        visit_bits(outside_band4(params, q), 4 * g, |j| q[j], &mut f);
    }
    if !tail.is_empty() {
        let mut q = [Vec4::ZERO; 4];
        q[..tail.len()].copy_from_slice(tail);
        visit_bits(outside_band4(params, q), points.len() - tail.len(), |j| q[j], &mut f);
    }
}

/// [`for_each_outside_band`] of valid points given as columns (`f(k,
/// point k)`, w = 1): no transpose, the x, y and z of four points are
/// already lanes; the last few masked.
#[inline]
pub fn for_each_outside_band_columns(
    params: &PlaneFilterParams,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    mut f: impl FnMut(usize, Vec4),
) {
    let n = xs.len().min(ys.len()).min(zs.len());
    let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
    let full = n / 4 * 4;
    let at = |k: usize| Vec4::new(xs[k], ys[k], zs[k], 1.0);
    for k in (0..full).step_by(4) {
        let lanes = |c: &[f32]| Vec4::from_slice(&c[k..k + 4]);
        let bits = outside_band_xyz(params, lanes(xs), lanes(ys), lanes(zs));
        visit_bits(bits, k, |j| at(k + j), &mut f);
    }
    if full < n {
        let lanes = |c: &[f32]| {
            let mut l = [0.0; 4];
            l[..n - full].copy_from_slice(&c[full..]);
            Vec4::from_array(l)
        };
        let bits = outside_band_xyz(params, lanes(xs), lanes(ys), lanes(zs)) & ((1 << (n - full)) - 1);
        visit_bits(bits, full, |j| at(full + j), &mut f);
    }
}

/// Compact the kept points of `points` (in order) into `out_points` / `out_index`.
pub fn plane_filter(params: &PlaneFilterParams, points: &[Vec4], out_points: &mut Vec<Vec4>, out_index: &mut Vec<u32>) {
    let n = (params.n_points as usize).min(points.len());
    let parts: Vec<Vec<(Vec4, u32)>> = points[..n]
        .par_chunks(16_384)
        .enumerate()
        .map(|(c, chunk)| {
            chunk
                .iter()
                .enumerate()
                .filter(|(_, p)| keep(params, **p))
                .map(|(i, p)| (*p, (c * 16_384 + i) as u32))
                .collect()
        })
        .collect();
    out_points.clear();
    out_index.clear();
    for part in parts {
        for (p, i) in part {
            out_points.push(p);
            out_index.push(i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit j of `outside_band4` is `keep` of point j: on each side of each
    /// bound and exactly on it (s = z − 1 is exact there), far from the
    /// band, with NaN and infinite coordinates, zero, negative and NaN w;
    /// over every tail, the visits in order, of the points and of their
    /// valid ones as columns.
    #[test]
    fn four_wide_band_test_is_keep() {
        let params = PlaneFilterParams {
            plane: [0.0, 0.0, 1.0, -1.0],
            below: 0.25,
            above: 0.5,
            mode: 1,
            n_points: 0,
        };
        let mut pts = Vec::new();
        for z in [0.75f32, 1.5, 1.0, 0.2, 3.0] {
            for z in [z.next_down(), z, z.next_up()] {
                for (x, w) in [
                    (0.3, 1.0),
                    (-2.0, 0.5),
                    (0.0, 0.0),
                    (1.0, -1.0),
                    (0.0, f32::NAN),
                    (f32::NAN, 1.0),
                ] {
                    pts.push(Vec4::new(x, 0.1, z, w));
                }
            }
        }
        pts.extend([
            Vec4::new(0.0, 0.0, f32::INFINITY, 1.0),
            Vec4::new(0.0, 0.0, f32::NEG_INFINITY, 1.0),
        ]);
        let mut kept = [0; 2];
        for quad in pts.chunks_exact(4) {
            let bits = outside_band4(&params, [quad[0], quad[1], quad[2], quad[3]]);
            assert_eq!(bits >> 4, 0);
            for (j, &p) in quad.iter().enumerate() {
                assert_eq!(bits >> j & 1 == 1, keep(&params, p), "{p}");
                kept[keep(&params, p) as usize] += 1;
            }
        }
        assert_eq!(pts.len() % 4, 0);
        assert!(kept[0] > 20 && kept[1] > 20, "{kept:?}");
        // Every length, so every tail: the kept points in order.
        for n in 0..=pts.len().min(13) {
            for from in [0, 3, 50] {
                let pts = &pts[from..from + n];
                let mut got = Vec::new();
                for_each_outside_band(&params, pts, |k, p| got.push((k, p.to_array().map(f32::to_bits))));
                let want: Vec<_> = (0..n)
                    .filter(|&k| keep(&params, pts[k]))
                    .map(|k| (k, pts[k].to_array().map(f32::to_bits)))
                    .collect();
                assert_eq!(got, want, "{n} points from {from}");
                // The same points' valid ones as columns: the same visits
                // (k: the index among the valid ones, w = 1).
                let valid: Vec<Vec4> = pts.iter().copied().filter(|p| !(p.w <= 0.0)).collect();
                let col = |f: fn(&Vec4) -> f32| valid.iter().map(f).collect::<Vec<f32>>();
                let mut got = Vec::new();
                for_each_outside_band_columns(&params, &col(|p| p.x), &col(|p| p.y), &col(|p| p.z), |k, p| {
                    got.push((k, p.to_array().map(f32::to_bits)))
                });
                let want: Vec<_> = (0..valid.len())
                    .filter(|&k| keep(&params, valid[k]))
                    .map(|k| (k, valid[k].truncate().extend(1.0).to_array().map(f32::to_bits)))
                    .collect();
                assert_eq!(got, want, "{n} points from {from} as columns");
            }
        }
    }
}
