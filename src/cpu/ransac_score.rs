//! CPU twin of `shaders/ransac_score.wgsl`: every hypothesis scored on the
//! same points (all, or a seeded subsample), counting inliers of eq. 3.33
//! (ρ ≤ ψ5, tested as (n·(p − p0))² ≤ ψ5²|n|²) and an MSAC cost
//! (Σ min(ρ², ψ5²), quantised to 16 bits per point); then the best
//! hypothesis: most inliers, then lowest cost, then lowest index.
//!
//! Argument order = binding order: (params, points, hypotheses, counts, costs).

use glam::Vec4;
use rayon::prelude::*;

use crate::layout::{Hypothesis, RansacParams};
use crate::rng::hash3;

/// Index of the j-th scored point.
#[inline]
pub fn sample_index(params: &RansacParams, j: u32) -> u32 {
    if params.scored_points() == params.n_points {
        j
    } else {
        hash3(params.seed ^ 0x5ca1_ab1e, j, 7) % params.n_points
    }
}

/// One point against one hypothesis: `Some(quantised cost)` for an inlier.
#[inline]
pub fn test(h: &Hypothesis, x: f32, y: f32, z: f32) -> (bool, u32) {
    let e = h.n[0] * (x - h.p0[0]) + h.n[1] * (y - h.p0[1]) + h.n[2] * (z - h.p0[2]);
    let e2 = e * e;
    if e2 <= h.t2nn {
        (true, (e2 * h.cost_scale).min(65535.0) as i32 as u32)
    } else {
        (false, 65535)
    }
}

/// Score every hypothesis; `counts[h]` inliers and `costs[h]` MSAC cost.
pub fn ransac_score(
    params: &RansacParams,
    points: &[Vec4],
    hypotheses: &[Hypothesis],
    counts: &mut [u32],
    costs: &mut [u32],
) {
    let m = params.scored_points();
    // Gather the scored points once, structure-of-arrays, so the inner loop vectorises.
    let (mut xs, mut ys, mut zs) = (
        Vec::with_capacity(m as usize),
        Vec::with_capacity(m as usize),
        Vec::with_capacity(m as usize),
    );
    for j in 0..m {
        let p = points[sample_index(params, j) as usize];
        xs.push(p.x);
        ys.push(p.y);
        zs.push(p.z);
    }
    counts
        .par_iter_mut()
        .zip(costs.par_iter_mut())
        .zip(hypotheses.par_iter())
        .for_each(|((count, cost), h)| {
            if h.valid == 0 {
                *count = 0;
                *cost = u32::MAX;
                return;
            }
            let (mut c, mut s) = (0u32, 0u32);
            for j in 0..xs.len() {
                let (inl, q) = test(h, xs[j], ys[j], zs[j]);
                c += inl as u32;
                s = s.wrapping_add(q);
            }
            *count = c;
            *cost = s;
        });
}

/// The best hypothesis: most inliers, then lowest cost, then lowest index; `None` when none is valid.
pub fn select(hypotheses: &[Hypothesis], counts: &[u32], costs: &[u32]) -> Option<u32> {
    let mut best: Option<u32> = None;
    for h in 0..hypotheses.len() {
        if hypotheses[h].valid == 0 {
            continue;
        }
        let better = match best {
            None => true,
            Some(b) => {
                let b = b as usize;
                counts[h] > counts[b] || (counts[h] == counts[b] && costs[h] < costs[b])
            }
        };
        if better {
            best = Some(h as u32);
        }
    }
    best
}
