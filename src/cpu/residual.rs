//! CPU twin of `shaders/residual.wgsl`: the soil band, the points below the
//! soil and the points outside the mask removed in one pass, the rest
//! compacted in pixel order (thesis sections 3.3-3.4, the early removal of
//! Figure 3.14).
//!
//! Argument order = binding order: (params, points, rgb_of, boxes, bits, out_points).

use glam::{Vec2, Vec4};

use crate::layout::ResidualParams;

/// The shader's `kept_w`: pixel `i`'s point as the kernel writes it, `None`
/// when it is removed. With mask 1 its `w` becomes its box tag
/// ([`crate::cpu::mask_warp::tag`]), which keeps spears of two boxes in two
/// clusters; otherwise the point is written as it is (w = 1).
#[inline]
pub fn kept(
    params: &ResidualParams,
    points: &[Vec4],
    rgb_of: &[Vec2],
    boxes: &[Vec4],
    bits: &[u32],
    i: usize,
) -> Option<Vec4> {
    if i >= params.n_points as usize {
        return None;
    }
    let p = points[i];
    if p.w <= 0.0 {
        return None;
    }
    let q = params.plane;
    let s = q[0] * p.x + q[1] * p.y + q[2] * p.z + q[3];
    if (s >= -params.below && s <= params.above) || !(s > 0.0) {
        return None;
    }
    match params.mask {
        0 => Some(p),
        2 => bits.get(i / 32).is_some_and(|w| w & (1 << (i % 32)) != 0).then_some(p),
        _ => {
            let n = (params.n_boxes as usize).min(boxes.len());
            match box_tag(params, p, i, rgb_of, &boxes[..n], params.margin) {
                0 => None,
                t => Some(p.truncate().extend(t as f32)),
            }
        }
    }
}

/// Mask 1's box tag of point `p` (pixel `i` now), looked up where it was
/// when the boxes were made ([`mask_pixel`]) through `rgb_of`: 0 outside
/// every box.
#[inline]
pub fn box_tag(params: &ResidualParams, p: Vec4, i: usize, rgb_of: &[Vec2], boxes: &[Vec4], margin: f32) -> u32 {
    box_tag_by(params, p, i, rgb_of, |q| crate::cpu::mask_warp::tag(boxes, q, margin))
}

/// [`box_tag`] with the RGB pixel's tag from `tag` (the CPU frame's
/// `mask_warp::BoxGrid`, which gives the same tag).
#[inline]
pub fn box_tag_by(params: &ResidualParams, p: Vec4, i: usize, rgb_of: &[Vec2], tag: impl Fn(Vec2) -> u32) -> u32 {
    mask_pixel(params, p, i)
        .and_then(|j| rgb_of.get(j))
        .map_or(0, |&q| tag(q))
}

/// The shader's `mask_pixel`: the depth pixel point `p` (pixel `i` now) had
/// when the boxes were made, `None` outside the image.
#[inline]
pub fn mask_pixel(params: &ResidualParams, p: Vec4, i: usize) -> Option<usize> {
    if params.shift[3] == 0.0 {
        return Some(i);
    }
    let s = params.shift;
    let q = [p.x + s[0], p.y + s[1], p.z + s[2]];
    if !(q[2] > 0.0) {
        return None;
    }
    let (x, y) = (q[0] / q[2], q[1] / q[2]);
    let r2 = x * x + y * y;
    let (k, t) = (params.dist_k, params.dist_p);
    let radial = (1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]))) / (1.0 + r2 * (k[3] + r2 * (t[2] + r2 * t[3])));
    let xd = x * radial + 2.0 * t[0] * x * y + t[1] * (r2 + 2.0 * x * x);
    let yd = y * radial + t[0] * (r2 + 2.0 * y * y) + 2.0 * t[1] * x * y;
    let u = (params.proj[0] * xd + params.proj[2] + 0.5).floor();
    let v = (params.proj[1] * yd + params.proj[3] + 0.5).floor();
    if !(u >= 0.0 && v >= 0.0 && u < params.width as f32 && v < params.height as f32) {
        return None;
    }
    Some(v as usize * params.width as usize + u as usize)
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
    out_points.extend((0..n).filter_map(|i| kept(params, points, rgb_of, boxes, bits, i)));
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
            words[i / 32] |= 1 << (i % 32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point seen now at some pixel, moved by `shift`, reprojects to the
    /// pixel whose ray (the calibration's inverse distortion) passes through
    /// it: the shift's projection and the ray table agree, for plumb bob and
    /// for the rational model (k4..k6) alike.
    #[test]
    fn shifted_points_reproject_through_the_ray_table() {
        let mut rational = crate::sim::kinect_v2();
        rational.distortion.k4 = 0.1;
        rational.distortion.k5 = 0.02;
        rational.distortion.k6 = 0.01;
        for calib in [crate::sim::kinect_v2(), rational] {
            reproject_through_the_ray_table(&calib);
        }
    }

    fn reproject_through_the_ray_table(calib: &crate::calib::CameraCalibration) {
        let rays = calib.ray_table();
        let mut params = ResidualParams::default().with_camera(calib);
        let shift = [0.01f32, -0.05, 0.07];
        params.shift = [shift[0], shift[1], shift[2], 1.0];
        let w = calib.width as usize;
        let mut checked = 0;
        for (v, u) in [
            (10usize, 10usize),
            (212, 256),
            (400, 500),
            (0, 511),
            (423, 0),
            (300, 77),
        ] {
            let j = v * w + u;
            let r = rays.rays[j];
            if r.w == 0.0 {
                continue;
            }
            // The point then (on pixel j's ray at 1.3 m), and now.
            let then = r.truncate() * 1.3 / r.z;
            let now = Vec4::new(then.x - shift[0], then.y - shift[1], then.z - shift[2], 1.0);
            assert_eq!(mask_pixel(&params, now, 0), Some(j), "pixel ({u}, {v})");
            checked += 1;
        }
        assert!(checked >= 5);
        // Behind the camera or outside the image: no pixel.
        assert_eq!(mask_pixel(&params, Vec4::new(0.0, 0.0, -0.5, 1.0), 0), None);
        assert_eq!(mask_pixel(&params, Vec4::new(5.0, 0.0, 1.0, 1.0), 0), None);
        // Shift off: the pixel itself.
        params.shift = [0.0; 4];
        assert_eq!(mask_pixel(&params, Vec4::new(5.0, 0.0, 1.0, 1.0), 7), Some(7));
    }
}
