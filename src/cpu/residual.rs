//! CPU twin of `shaders/residual.wgsl`: the soil band, the points below the
//! soil and the points outside the mask removed in one pass, the rest
//! compacted in pixel order (thesis sections 3.3-3.4, the early removal of
//! Figure 3.14).
//!
//! Argument order = binding order: (params, points, rgb_of, boxes, bits, out_points).

use glam::{Vec2, Vec4};

use crate::layout::ResidualParams;

/// The shader's test for pixel `i`.
#[inline]
pub fn keep(params: &ResidualParams, points: &[Vec4], rgb_of: &[Vec2], boxes: &[Vec4], bits: &[u32], i: usize) -> bool {
    if i >= params.n_points as usize {
        return false;
    }
    let p = points[i];
    if p.w <= 0.0 {
        return false;
    }
    let q = params.plane;
    let s = q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3];
    if (s >= -params.below && s <= params.above) || !(s > 0.0) {
        return false;
    }
    match params.mask {
        0 => true,
        2 => bits.get(i / 32).is_some_and(|w| w & (1 << (i % 32)) != 0),
        _ => {
            let n = (params.n_boxes as usize).min(boxes.len());
            rgb_of
                .get(i)
                .is_some_and(|&q| crate::cpu::mask_warp::inside(&boxes[..n], q, params.margin))
        }
    }
}

/// Compact the kept points into `out_points` (cleared first); returns how many.
pub fn residual(
    params: &ResidualParams,
    points: &[Vec4],
    rgb_of: &[Vec2],
    boxes: &[Vec4],
    bits: &[u32],
    out_points: &mut Vec<Vec4>,
) -> usize {
    out_points.clear();
    let n = (params.n_points as usize).min(points.len());
    out_points.extend(
        (0..n)
            .filter(|&i| keep(params, points, rgb_of, boxes, bits, i))
            .map(|i| points[i]),
    );
    out_points.len()
}

/// The per-pixel bits of a keep mask (`mask` 2): bit i % 32 of word i / 32.
pub fn pack_bits(keep: impl IntoIterator<Item = bool>, words: &mut Vec<u32>) {
    words.clear();
    for (i, k) in keep.into_iter().enumerate() {
        if i % 32 == 0 {
            words.push(0);
        }
        if k {
            *words.last_mut().expect("pushed above") |= 1 << (i % 32);
        }
    }
}
