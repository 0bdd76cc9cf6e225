//! CPU twin of `shaders/depth_to_points.wgsl`: 16-bit depth → organised cloud
//! (thesis eq. 3.1, line ~2360, through the ray table of `calib::RayTable`).
//!
//! Same operations in the same order as the shader, so the two give
//! bit-identical points. Argument order = the shader's binding order:
//! (params, depth, rays, points). Parallel over runs of pixels with rayon.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use crate::columns::{self, Run, ValidColumns};
use crate::error::{Error, Result};
use crate::layout::DepthToPointsParams;

/// Row `r` of the camera → bed transform applied to `p`, summed left to right.
#[inline]
fn bed_coord(r: [f32; 4], p: Vec3) -> f32 {
    r[0] * p.x + r[1] * p.y + r[2] * p.z + r[3]
}

#[inline]
fn inside_crop(params: &DepthToPointsParams, p: Vec3) -> bool {
    let b = [
        bed_coord(params.bed_row0, p),
        bed_coord(params.bed_row1, p),
        bed_coord(params.bed_row2, p),
    ];
    (0..3).all(|k| b[k] >= params.crop_min[k] && b[k] <= params.crop_max[k])
}

/// One pixel: the shader's `main` body.
#[inline]
pub fn point(params: &DepthToPointsParams, d: u16, ray: Vec4) -> Vec4 {
    let z = d as f32 * params.depth_scale;
    let p = Vec3::new(ray.x * z, ray.y * z, ray.z * z);
    let mut valid = d != 0 && ray.w > 0.0 && z >= params.z_min && z <= params.z_max;
    if valid && params.crop_enabled != 0 {
        valid = inside_crop(params, p);
    }
    if valid {
        p.extend(1.0)
    } else {
        Vec4::ZERO
    }
}

/// [`point`] of four pixels at once: the same f32 operations in the same
/// order, four lanes wide (the rays transposed to x, y, z, w rows), each
/// test evaluated for every pixel instead of branched on. Also how many of
/// the four are valid.
#[inline]
pub fn points4(params: &DepthToPointsParams, d: [u16; 4], rays: [Vec4; 4]) -> ([Vec4; 4], u32) {
    let (l, valid) = lanes4(params, d, rays);
    let out = l.transpose();
    ([out.x_axis, out.y_axis, out.z_axis, out.w_axis], valid.count_ones())
}

/// [`points4`] as lanes: the four points' x, y, z and w rows, and a bit
/// per valid point.
#[inline]
fn lanes4(params: &DepthToPointsParams, d: [u16; 4], rays: [Vec4; 4]) -> (glam::Mat4, u32) {
    let r = glam::Mat4::from_cols(rays[0], rays[1], rays[2], rays[3]).transpose();
    let raw = Vec4::from_array(d.map(|d| d as f32));
    let z = raw * params.depth_scale;
    let (x, y, zz) = (r.x_axis * z, r.y_axis * z, r.z_axis * z);
    let mut valid = raw.cmpne(Vec4::ZERO)
        & r.w_axis.cmpgt(Vec4::ZERO)
        & z.cmpge(Vec4::splat(params.z_min))
        & z.cmple(Vec4::splat(params.z_max));
    if params.crop_enabled != 0 {
        let rows = [params.bed_row0, params.bed_row1, params.bed_row2];
        for (k, row) in rows.iter().enumerate() {
            let b = x * row[0] + y * row[1] + zz * row[2] + row[3];
            valid &= b.cmpge(Vec4::splat(params.crop_min[k])) & b.cmple(Vec4::splat(params.crop_max[k]));
        }
    }
    let sel = |v: Vec4, or: Vec4| Vec4::select(valid, v, or);
    let lanes = glam::Mat4::from_cols(
        sel(x, Vec4::ZERO),
        sel(y, Vec4::ZERO),
        sel(zz, Vec4::ZERO),
        sel(Vec4::ONE, Vec4::ZERO),
    );
    (lanes, valid.bitmask())
}

/// The whole frame. Errors when the slices do not match `params`' size.
pub fn depth_to_points(params: &DepthToPointsParams, depth: &[u16], rays: &[Vec4], points: &mut [Vec4]) -> Result<()> {
    check(params, depth, rays, Some(points))?;
    chunks(depth, rays, points).for_each(|((out, d), r)| {
        run_pixels(params, d, r, Some(out), None);
    });
    Ok(())
}

/// [`depth_to_points`], also writing the valid points into `cols` (their
/// runs are the pixels' runs of [`crate::compact::CHUNK`]): what RANSAC
/// and the residual pass read, without a pass of their own.
pub fn depth_to_points_columns(
    params: &DepthToPointsParams,
    depth: &[u16],
    rays: &[Vec4],
    points: &mut [Vec4],
    cols: &mut ValidColumns,
) -> Result<()> {
    check(params, depth, rays, Some(points))?;
    cols.fill_runs(points.len(), chunks(depth, rays, points), |((out, d), r), mut run| {
        run_pixels(params, d, r, Some(out), Some(&mut run))
    });
    Ok(())
}

/// The valid points into `cols` alone, as [`depth_to_points_columns`]
/// writes them, without the organised cloud: the CPU frame with RANSAC
/// reads nothing else.
pub fn depth_to_columns(
    params: &DepthToPointsParams,
    depth: &[u16],
    rays: &[Vec4],
    cols: &mut ValidColumns,
) -> Result<()> {
    let n = check(params, depth, rays, None)?;
    const C: usize = crate::compact::CHUNK;
    cols.fill_runs(n, depth.par_chunks(C).zip(rays.par_chunks(C)), |(d, r), mut run| {
        run_pixels(params, d, r, None, Some(&mut run))
    });
    Ok(())
}

/// The frame's pixel count, or an error when the slices (and the points,
/// where given) do not match `params`' size.
fn check(params: &DepthToPointsParams, depth: &[u16], rays: &[Vec4], points: Option<&[Vec4]>) -> Result<usize> {
    let n = params.width as usize * params.height as usize;
    let p = points.map_or(n, |p| p.len());
    if depth.len() != n || rays.len() != n || p != n {
        return Err(Error::Frame(format!(
            "depth_to_points: {}x{} needs {n} depth samples, rays and points; got {}, {} and {p}",
            params.width,
            params.height,
            depth.len(),
            rays.len(),
        )));
    }
    Ok(n)
}

/// The frame in parallel runs of [`crate::compact::CHUNK`] pixels (a
/// pixel's point depends on its depth and ray alone).
#[allow(clippy::type_complexity)]
fn chunks<'a>(
    depth: &'a [u16],
    rays: &'a [Vec4],
    points: &'a mut [Vec4],
) -> impl IndexedParallelIterator<Item = ((&'a mut [Vec4], &'a [u16]), &'a [Vec4])> {
    const C: usize = crate::compact::CHUNK;
    points
        .par_chunks_mut(C)
        .zip(depth.par_chunks(C))
        .zip(rays.par_chunks(C))
}

/// One run of pixels, four at a time; returns how many are valid. With
/// `out`, each pixel's point is written there; with `cols`, also at the
/// run's next free slot, which advances past a valid one only (no branch
/// per pixel).
fn run_pixels(
    params: &DepthToPointsParams,
    d: &[u16],
    r: &[Vec4],
    mut out: Option<&mut [Vec4]>,
    mut cols: Option<&mut Run<'_>>,
) -> usize {
    let full = d.len() / 4 * 4;
    let mut valid = 0;
    for (q, (d, r)) in d[..full].chunks_exact(4).zip(r.chunks_exact(4)).enumerate() {
        let (l, bits) = lanes4(params, [d[0], d[1], d[2], d[3]], [r[0], r[1], r[2], r[3]]);
        let p = || {
            let t = l.transpose();
            [t.x_axis, t.y_axis, t.z_axis, t.w_axis]
        };
        if let Some(o) = out.as_deref_mut() {
            o[4 * q..4 * q + 4].copy_from_slice(&p());
        }
        match cols.as_deref_mut() {
            // All four valid (most of a frame): their lanes as they are.
            Some(c) if bits == 0b1111 => valid = c.put4(valid, [l.x_axis, l.y_axis, l.z_axis], 4 * q),
            Some(c) => valid = c.put_valid(valid, &p(), 4 * q),
            None => valid += bits.count_ones() as usize,
        }
    }
    for (j, (&d, &r)) in d.iter().zip(r).enumerate().skip(full) {
        let p = point(params, d, r);
        if let Some(o) = out.as_deref_mut() {
            o[j] = p;
        }
        if let Some(c) = cols.as_deref_mut() {
            c.put(valid, p, j);
        }
        valid += columns::valid(p) as usize;
    }
    valid
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(crop: bool) -> DepthToPointsParams {
        DepthToPointsParams {
            width: 0,
            height: 0,
            crop_enabled: crop as u32,
            depth_scale: 0.001,
            z_min: 0.5,
            z_max: 2.0,
            // bed x = camera x, bed y = camera y, bed z = 1.5 − camera z.
            bed_row0: [1.0, 0.0, 0.0, 0.0],
            bed_row1: [0.0, 1.0, 0.0, 0.0],
            bed_row2: [0.0, 0.0, -1.0, 1.5],
            crop_min: [-0.25, -0.5, 0.0, 0.0],
            crop_max: [0.25, 0.5, 0.75, 0.0],
            ..Default::default()
        }
    }

    /// Four pixels at a time give what one at a time gives, bit for bit:
    /// on both sides of the range's and the crop box's bounds (depths of
    /// 500 and 2000 units are 0.5 and 2.0 m; the crop's z bound is at 0.75
    /// and 1.5 m), zero depth, rays with w ≤ 0 and NaN, with the crop on and off;
    /// and the frame, tails of rows included, is the pixels'.
    #[test]
    fn four_pixels_at_a_time_are_each_pixel() {
        let depths = [
            0u16, 499, 500, 501, 749, 750, 751, 1000, 1499, 1500, 1501, 1999, 2000, 2001, 65535,
        ];
        let rays = [
            Vec4::new(0.0, 0.0, 1.0, 1.0),
            Vec4::new(0.25, -0.5, 1.0, 1.0),
            Vec4::new(0.3, 0.1, 1.0, 1.0),
            Vec4::new(-0.1, 0.6, 1.0, 0.5),
            Vec4::new(0.1, 0.1, 1.0, 0.0),
            Vec4::new(0.1, 0.1, 1.0, -1.0),
            Vec4::new(f32::NAN, 0.1, 1.0, 1.0),
            Vec4::new(0.1, 0.1, 1.0, f32::NAN),
        ];
        let mut pix: Vec<(u16, Vec4)> = Vec::new();
        for &d in &depths {
            for &r in &rays {
                pix.push((d, r));
            }
        }
        let bits = |p: Vec4| p.to_array().map(f32::to_bits);
        let mut kept = [0; 2];
        for crop in [false, true] {
            let prm = params(crop);
            for q in pix.chunks_exact(4) {
                let (got, valid) = points4(&prm, [q[0].0, q[1].0, q[2].0, q[3].0], [q[0].1, q[1].1, q[2].1, q[3].1]);
                for (j, &(d, r)) in q.iter().enumerate() {
                    let want = point(&prm, d, r);
                    assert_eq!(bits(got[j]), bits(want), "depth {d}, ray {r}, crop {crop}");
                    kept[(want.w > 0.0) as usize] += 1;
                }
                assert_eq!(valid as usize, got.iter().filter(|p| p.w > 0.0).count());
            }
            // Rows of 7 (a quad and a tail of 3) over 8 rows.
            let (w, h) = (7usize, 8usize);
            let n = w * h;
            let frame = DepthToPointsParams {
                width: w as u32,
                height: h as u32,
                ..prm
            };
            let depth: Vec<u16> = (0..n).map(|i| pix[(i * 5) % pix.len()].0).collect();
            let ray: Vec<Vec4> = (0..n).map(|i| pix[(i * 3) % pix.len()].1).collect();
            let mut out = vec![Vec4::splat(9.0); n];
            depth_to_points(&frame, &depth, &ray, &mut out).unwrap();
            for i in 0..n {
                assert_eq!(
                    bits(out[i]),
                    bits(point(&frame, depth[i], ray[i])),
                    "pixel {i}, crop {crop}"
                );
            }
        }
        assert!(kept[0] > 50 && kept[1] > 30, "{kept:?}");
    }

    /// The frame's valid points (and their pixels) written as the pixels
    /// are converted are those of the cloud it gives: a frame of more than one run whose
    /// rows (of 181) end inside a quad and whose last run ends in a tail
    /// of 3, its pixels valid and not in
    /// stretches of every length.
    #[test]
    fn columns_are_the_clouds_valid_points() {
        let (w, h) = (181usize, 203usize);
        let n = w * h;
        assert!(n > crate::compact::CHUNK);
        let prm = DepthToPointsParams {
            width: w as u32,
            height: h as u32,
            ..params(true)
        };
        let mut depth: Vec<u16> = (0..n).map(|i| [0, 1000, 1200, 400, 1100][(i * i / 7) % 5]).collect();
        let mut ray: Vec<Vec4> = (0..n)
            .map(|i| Vec4::new((i % w) as f32 * 0.004 - 0.3, (i / w) as f32 * 0.002 - 0.2, 1.0, 1.0))
            .collect();
        // The tail's pixels valid, each another point than in the first frame.
        for i in n - 3..n {
            (depth[i], ray[i].x) = (1000 + i as u16 % 7, 0.0);
        }
        let mut out = vec![Vec4::ZERO; n];
        let (mut cols, mut alone) = (ValidColumns::default(), ValidColumns::default());
        // Twice: the second frame's columns overwrite the first's.
        for d in [vec![1100u16; n], depth] {
            depth_to_points_columns(&prm, &d, &ray, &mut out, &mut cols).unwrap();
            // The columns made without the cloud are the same.
            depth_to_columns(&prm, &d, &ray, &mut alone).unwrap();
            let mut want = ValidColumns::default();
            want.fill(&out);
            let want = want.view();
            for got in [cols.view(), alone.view()] {
                assert_eq!(got.len(), want.len());
                assert!(got.len() > n / 4 && got.len() < n, "{} of {n}", got.len());
                for i in 0..want.len() {
                    assert_eq!(got.point(i), want.point(i), "valid point {i}");
                }
                for r in 0..want.runs() {
                    assert_eq!(got.run(r).3, want.run(r).3, "the cloud indices of run {r}");
                }
            }
        }
        assert!(depth_to_columns(&prm, &vec![1000u16; n - 1], &ray, &mut alone).is_err());
    }
}
