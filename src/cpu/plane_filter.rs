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
