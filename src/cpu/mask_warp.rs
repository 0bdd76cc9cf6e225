//! CPU twin of `shaders/mask_warp.wgsl`: the same comparisons per depth
//! pixel, in parallel; a kept point's `w` is its box [`tag`]. Also the
//! host-side table maker both backends use.

use glam::{Vec2, Vec4};
use rayon::prelude::*;

use crate::error::Result;
use crate::layout::MaskWarpParams;

mod grid;
pub use grid::BoxGrid;

/// The RGB pixel of every depth pixel (u, v) of a `width` x `height` image,
/// through the inverse of `rgb_to_depth` (thesis eq. 4.7), computed in f64.
/// A near-singular homography is an error; pixels mapped behind the RGB
/// camera (w <= 0) get (-1e30, -1e30), inside no box.
pub fn rgb_table(rgb_to_depth: &crate::homography::H, width: u32, height: u32) -> Result<Vec<Vec2>> {
    let inv = crate::homography::invert(rgb_to_depth)?;
    Ok((0..width as usize * height as usize)
        .into_par_iter()
        .map(|i| {
            let (u, v) = ((i % width as usize) as f64, (i / width as usize) as f64);
            let w = inv[2][0] * u + inv[2][1] * v + inv[2][2];
            if !(w > 1e-12) {
                return Vec2::splat(-1e30);
            }
            let x = (inv[0][0] * u + inv[0][1] * v + inv[0][2]) / w;
            let y = (inv[1][0] * u + inv[1][1] * v + inv[1][2]) / w;
            if x.is_finite() && y.is_finite() {
                Vec2::new(x as f32, y as f32)
            } else {
                Vec2::splat(-1e30)
            }
        })
        .collect())
}

/// The slices `params` describes must be there (both backends check).
pub fn check_lengths(params: &MaskWarpParams, rgb_of: usize, boxes: usize, points: usize, out: usize) -> Result<()> {
    let n = params.n_pixels as usize;
    if rgb_of < n || points < n || out < n || boxes < params.n_boxes as usize {
        return Err(crate::Error::Frame(format!(
            "mask_warp: {n} pixels and {} boxes asked, but the table has {rgb_of}, the cloud {points}, the output {out} and the boxes {boxes}",
            params.n_boxes
        )));
    }
    Ok(())
}

/// The kept points (zero elsewhere), as the kernel writes them.
pub fn mask_warp(
    params: &MaskWarpParams,
    rgb_of: &[Vec2],
    boxes: &[Vec4],
    points: &[Vec4],
    out: &mut [Vec4],
) -> Result<()> {
    check_lengths(params, rgb_of.len(), boxes.len(), points.len(), out.len())?;
    let m = params.margin;
    let boxes = &boxes[..params.n_boxes as usize];
    out[..params.n_pixels as usize]
        .par_iter_mut()
        .enumerate()
        .for_each(|(i, o)| {
            let (p, q) = (points[i], rgb_of[i]);
            let t = if p.w != 0.0 { tag(boxes, q, m) } else { 0 };
            *o = if t != 0 {
                p.truncate().extend(t as f32)
            } else {
                Vec4::ZERO
            };
        });
    Ok(())
}

/// Which box RGB pixel `q` belongs to: 1 + the index of the box (grown by
/// `m`) whose centre is nearest to `q` across the image (|q.x − centre x|;
/// ties to the smaller index), or 0 when no box holds it (degenerate boxes
/// hold nothing). The shaders' `tag`.
///
/// Kept points carry it in `w`, and the cluster stage links two points only
/// when their tags are equal: the CNN saw one spear per box, so two spears
/// in two boxes stay two clusters even where a flying pixel, a leaf or 2 cm
/// of air would join them (spears stand up in the image, hence the x
/// distance alone; a clod's box over a spear's base does not take the base).
#[inline]
pub fn tag(boxes: &[Vec4], q: Vec2, m: f32) -> u32 {
    let mut best = (0u32, f32::INFINITY);
    for (b, r) in boxes.iter().enumerate() {
        if let Some(d) = box_distance(*r, q, m) {
            if d < best.1 {
                best = (b as u32 + 1, d);
            }
        }
    }
    best.0
}

/// |q.x − box centre x| when box `r` grown by `m` holds `q`, else `None`
/// (common.wgsl's `box_distance`).
#[inline]
pub(crate) fn box_distance(r: Vec4, q: Vec2, m: f32) -> Option<f32> {
    (r.z >= r.x && r.w >= r.y && q.x >= r.x - m && q.x <= r.z + m && q.y >= r.y - m && q.y <= r.w + m)
        .then(|| (q.x - 0.5 * (r.x + r.z)).abs())
}
