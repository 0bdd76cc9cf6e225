//! CPU twin of `shaders/ransac_hypotheses.wgsl`: one plane hypothesis per
//! index h from a triplet of points drawn by a counter-based hash of
//! (seed, h, draw), so both backends draw the same triplets (thesis eq. 3.32:
//! the exact plane through three sampled points).
//!
//! Argument order = binding order: (params, points, hypotheses).

use glam::Vec4;
use rayon::prelude::*;

use crate::layout::{Hypothesis, RansacParams};
use crate::rng::hash3;

/// Draws tried per hypothesis before it is marked degenerate.
pub const MAX_ATTEMPTS: u32 = 8;

/// Hypothesis h (the shader's `main` body).
pub fn hypothesis(params: &RansacParams, points: &[Vec4], h: u32) -> Hypothesis {
    hypothesis_of(params, &|i| points[i as usize], h)
}

/// [`hypothesis`] with point `i` (below `params.n_points`) from `point`:
/// only its x, y and z are read.
#[inline]
pub fn hypothesis_of(params: &RansacParams, point: &impl Fn(u32) -> Vec4, h: u32) -> Hypothesis {
    let n = params.n_points;
    if n < 3 {
        return Hypothesis::default();
    }
    let t = params.threshold;
    for a in 0..MAX_ATTEMPTS {
        let i0 = hash3(params.seed, h, 3 * a) % n;
        let i1 = hash3(params.seed, h, 3 * a + 1) % n;
        let i2 = hash3(params.seed, h, 3 * a + 2) % n;
        if i0 == i1 || i1 == i2 || i0 == i2 {
            continue;
        }
        let (p0, p1, p2) = (point(i0), point(i1), point(i2));
        let e1 = [p1.x - p0.x, p1.y - p0.y, p1.z - p0.z];
        let e2 = [p2.x - p0.x, p2.y - p0.y, p2.z - p0.z];
        let mut nv = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let nn = nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2];
        let l1 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2];
        let l2 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2];
        // Collinear (sin² of the angle below 1e-6) or coincident: draw again.
        if !(nn > 1e-6 * l1 * l2) {
            continue;
        }
        // Orient the normal towards the origin (the camera).
        let s = nv[0] * p0.x + nv[1] * p0.y + nv[2] * p0.z;
        if s > 0.0 {
            nv = [-nv[0], -nv[1], -nv[2]];
        }
        let t2nn = t * t * nn;
        return Hypothesis {
            n: nv,
            valid: 1,
            p0: [p0.x, p0.y, p0.z],
            t2nn,
            cost_scale: 65535.0 / t2nn,
            ..Default::default()
        };
    }
    Hypothesis::default()
}

/// Every hypothesis.
pub fn ransac_hypotheses(params: &RansacParams, points: &[Vec4], hypotheses: &mut [Hypothesis]) {
    ransac_hypotheses_of(params, &|i| points[i as usize], hypotheses);
}

/// [`ransac_hypotheses`] with the points from `point` ([`hypothesis_of`]).
pub fn ransac_hypotheses_of(
    params: &RansacParams,
    point: &(impl Fn(u32) -> Vec4 + Sync),
    hypotheses: &mut [Hypothesis],
) {
    hypotheses
        .par_iter_mut()
        .enumerate()
        .for_each(|(h, out)| *out = hypothesis_of(params, point, h as u32));
}
