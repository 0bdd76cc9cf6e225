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
    let sp = ScoredPoints::gather(params, points);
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
            *count = sp.count(h);
            *cost = sp.cost(h);
        });
}

/// The scored points, gathered structure-of-arrays.
pub struct ScoredPoints {
    pub xs: Vec<f32>,
    pub ys: Vec<f32>,
    pub zs: Vec<f32>,
}

impl ScoredPoints {
    pub fn gather(params: &RansacParams, points: &[Vec4]) -> Self {
        let m = params.scored_points() as usize;
        let (mut xs, mut ys, mut zs) = (Vec::with_capacity(m), Vec::with_capacity(m), Vec::with_capacity(m));
        for j in 0..m as u32 {
            let p = points[sample_index(params, j) as usize];
            xs.push(p.x);
            ys.push(p.y);
            zs.push(p.z);
        }
        ScoredPoints { xs, ys, zs }
    }

    /// Inliers of `h` (the count of [`test`], in a loop the compiler vectorises).
    pub fn count(&self, h: &Hypothesis) -> u32 {
        let (nx, ny, nz) = (h.n[0], h.n[1], h.n[2]);
        let (px, py, pz) = (h.p0[0], h.p0[1], h.p0[2]);
        let t = h.t2nn;
        let mut c = 0u32;
        for ((&x, &y), &z) in self.xs.iter().zip(&self.ys).zip(&self.zs) {
            let e = nx * (x - px) + ny * (y - py) + nz * (z - pz);
            c += (e * e <= t) as u32;
        }
        c
    }

    /// MSAC cost of `h` (the sum of [`test`]'s costs).
    pub fn cost(&self, h: &Hypothesis) -> u32 {
        let mut s = 0u32;
        for ((&x, &y), &z) in self.xs.iter().zip(&self.ys).zip(&self.zs) {
            s = s.wrapping_add(test(h, x, y, z).1);
        }
        s
    }
}

/// The CPU backend's selection: inlier counts of every hypothesis (vectorised),
/// MSAC costs only where the best count is tied — the same winner as
/// [`ransac_score`] + [`select`], computed faster. Returns (winner, its count).
pub fn score_and_select(params: &RansacParams, points: &[Vec4], hypotheses: &[Hypothesis]) -> Option<(u32, u32)> {
    let sp = ScoredPoints::gather(params, points);
    let counts: Vec<u32> = hypotheses
        .par_iter()
        .map(|h| if h.valid == 0 { 0 } else { sp.count(h) })
        .collect();
    let top = hypotheses
        .iter()
        .zip(&counts)
        .filter(|(h, _)| h.valid != 0)
        .map(|(_, &c)| c)
        .max()?;
    let tied: Vec<u32> = (0..hypotheses.len() as u32)
        .filter(|&h| hypotheses[h as usize].valid != 0 && counts[h as usize] == top)
        .collect();
    let best = if tied.len() == 1 {
        tied[0]
    } else {
        let costs: Vec<u32> = tied.par_iter().map(|&h| sp.cost(&hypotheses[h as usize])).collect();
        let k = (0..tied.len()).min_by_key(|&k| (costs[k], tied[k]))?;
        tied[k]
    };
    Some((best, top))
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
