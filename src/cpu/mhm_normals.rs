//! CPU twin of `shaders/mhm_normals.wgsl`: the modified Hyun's method's
//! sample grid and local normals (thesis section 3.3.4, eqs. 3.14-3.31).
//!
//! Samples s(i2, j2) = *p(i2·β, j2·α) (0-based). At each, k1 is the direction
//! of the least-squares line through the valid points *p(i1 + q, j1),
//! q = 0..=win_rows (down the column), and k2 through *p(i1, j1 + q),
//! q = 0..=win_cols (along the row): each coordinate is regressed on q
//! (eq. 3.15's 2-D line fit, solved in closed form, eq. 3.20), and since the
//! slopes of x, y and z share one positive denominator only their numerators
//! are kept — the direction without a division. n = k1 × k2 (eq. 3.4),
//! oriented towards the camera, left unnormalised (the grouping tests are
//! written for any length). Invalid neighbours are skipped; a window with
//! fewer than `min_points` valid points gives no normal (w = 0).
//!
//! Argument order = binding order: (params, cloud, normals, samples).

use glam::Vec4;
use rayon::prelude::*;

use crate::layout::MhmParams;

/// Grid for a `width x height` cloud with spacing α (columns) and β (rows).
pub fn grid(width: u32, height: u32, alpha: u32, beta: u32) -> (u32, u32) {
    (width.div_ceil(alpha.max(1)), height.div_ceil(beta.max(1)))
}

/// Slope numerators of x, y, z against q over the valid points `pts(q)`.
#[inline]
fn direction(n_q: u32, pts: impl Fn(u32) -> Option<Vec4>, min_points: u32) -> Option<[f32; 3]> {
    let (mut c, mut sq, mut sqq) = (0f32, 0f32, 0f32);
    let (mut sx, mut sy, mut sz) = (0f32, 0f32, 0f32);
    let (mut qx, mut qy, mut qz) = (0f32, 0f32, 0f32);
    for q in 0..n_q {
        let Some(p) = pts(q) else { continue };
        if p.w <= 0.0 {
            continue;
        }
        let qf = q as f32;
        c += 1.0;
        sq += qf;
        sqq += qf * qf;
        sx += p.x;
        sy += p.y;
        sz += p.z;
        qx += qf * p.x;
        qy += qf * p.y;
        qz += qf * p.z;
    }
    let den = c * sqq - sq * sq;
    if c < min_points as f32 || den <= 0.0 {
        return None;
    }
    Some([c * qx - sq * sx, c * qy - sq * sy, c * qz - sq * sz])
}

/// Sample `k` (the shader's `main` body): (normal, sample point).
pub fn sample(params: &MhmParams, cloud: &[Vec4], k: u32) -> (Vec4, Vec4) {
    let (w, h) = (params.width, params.height);
    let (j2, i2) = (k % params.n_cols, k / params.n_cols);
    let (i1, j1) = (i2 * params.beta, j2 * params.alpha);
    let at = |i: u32, j: u32| cloud[(i * w + j) as usize];
    let s = at(i1, j1);
    if s.w <= 0.0 {
        return (Vec4::ZERO, Vec4::ZERO);
    }
    let rows = (params.win_rows + 1).min(h - i1);
    let cols = (params.win_cols + 1).min(w - j1);
    let k1 = direction(rows, |q| Some(at(i1 + q, j1)), params.min_points);
    let k2 = direction(cols, |q| Some(at(i1, j1 + q)), params.min_points);
    let (Some(a), Some(b)) = (k1, k2) else {
        return (Vec4::ZERO, s);
    };
    let mut n = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    if !(nn > 0.0) {
        return (Vec4::ZERO, s);
    }
    if n[0] * s.x + n[1] * s.y + n[2] * s.z > 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    (Vec4::new(n[0], n[1], n[2], 1.0), s)
}

/// Every sample: `normals[k]` (w = 1 valid) and `samples[k]` (the grid point).
pub fn mhm_normals(params: &MhmParams, cloud: &[Vec4], normals: &mut [Vec4], samples: &mut [Vec4]) {
    normals
        .par_iter_mut()
        .zip(samples.par_iter_mut())
        .enumerate()
        .for_each(|(k, (n, s))| (*n, *s) = sample(params, cloud, k as u32));
}
