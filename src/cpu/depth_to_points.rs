//! CPU twin of `shaders/depth_to_points.wgsl`: 16-bit depth → organised cloud
//! (thesis eq. 3.1, line ~2360, through the ray table of `calib::RayTable`).
//!
//! Same operations in the same order as the shader, so the two give
//! bit-identical points. Argument order = the shader's binding order:
//! (params, depth, rays, points). Parallel over rows with rayon.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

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

/// The whole frame. Errors when the slices do not match `params`' size.
pub fn depth_to_points(params: &DepthToPointsParams, depth: &[u16], rays: &[Vec4], points: &mut [Vec4]) -> Result<()> {
    let n = params.width as usize * params.height as usize;
    if depth.len() != n || rays.len() != n || points.len() != n {
        return Err(Error::Frame(format!(
            "depth_to_points: {}x{} needs {n} depth samples, rays and points; got {}, {} and {}",
            params.width,
            params.height,
            depth.len(),
            rays.len(),
            points.len()
        )));
    }
    let w = (params.width as usize).max(1);
    points
        .par_chunks_mut(w)
        .zip(depth.par_chunks(w))
        .zip(rays.par_chunks(w))
        .for_each(|((out, d), r)| {
            for ((o, &d), &r) in out.iter_mut().zip(d).zip(r) {
                *o = point(params, d, r);
            }
        });
    Ok(())
}
