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

/// Scored points per invocation of the shader's `score`
/// (`shaders/ransac_common.wgsl::SCORE_PER`): its grid is over blocks of
/// 256 · SCORE_PER points (`cpu::plane_solve::args`, `gpu::ransac_score`).
pub const SCORE_PER: u32 = 16;

/// The scored points, gathered structure-of-arrays.
#[derive(Default)]
pub struct ScoredPoints {
    pub xs: Vec<f32>,
    pub ys: Vec<f32>,
    pub zs: Vec<f32>,
}

impl ScoredPoints {
    pub fn gather(params: &RansacParams, points: &[Vec4]) -> Self {
        let mut sp = ScoredPoints::default();
        sp.gather_into(params, points);
        sp
    }

    /// [`ScoredPoints::gather`] into these buffers.
    pub fn gather_into(&mut self, params: &RansacParams, points: &[Vec4]) {
        self.gather_of(params, |i| points[i as usize]);
    }

    /// [`ScoredPoints::gather_into`] with point `i` (below
    /// `params.n_points`) from `point`: only its x, y and z are read. In
    /// parallel over runs of samples (each a hash, a division and a read
    /// from anywhere in the cloud).
    pub fn gather_of(&mut self, params: &RansacParams, point: impl Fn(u32) -> Vec4 + Sync) {
        const RUN: usize = 1024;
        let m = params.scored_points() as usize;
        for v in [&mut self.xs, &mut self.ys, &mut self.zs] {
            v.clear();
            v.resize(m, 0.0);
        }
        self.xs
            .par_chunks_mut(RUN)
            .zip(self.ys.par_chunks_mut(RUN))
            .zip(self.zs.par_chunks_mut(RUN))
            .enumerate()
            .for_each(|(c, ((xs, ys), zs))| {
                for (k, ((x, y), z)) in xs.iter_mut().zip(ys.iter_mut()).zip(zs.iter_mut()).enumerate() {
                    let p = point(sample_index(params, (c * RUN + k) as u32));
                    (*x, *y, *z) = (p.x, p.y, p.z);
                }
            });
    }

    /// Inliers of `h` (the count of [`test`], in a loop the compiler vectorises).
    pub fn count(&self, h: &Hypothesis) -> u32 {
        self.count_range(h, 0, self.xs.len())
    }

    /// Inliers of `h` among scored points `from..to`: the same f32
    /// operations in the same order on every path, 8 lanes wide where the
    /// CPU has AVX2 (the results are identical; Rust never fuses a
    /// multiply and an add).
    pub fn count_range(&self, h: &Hypothesis, from: usize, to: usize) -> u32 {
        let (xs, ys, zs) = (&self.xs[from..to], &self.ys[from..to], &self.zs[from..to]);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { count_avx2(h, xs, ys, zs) };
        }
        count_lanes(h, xs, ys, zs)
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

/// Points scored between two checks of the bound.
const BLOCK: usize = 1024;

/// Inliers of `h` among the points of the columns, in a loop the compiler
/// vectorises (also the refinement's count-only pass, `plane_fit`).
#[inline(always)]
pub(crate) fn count_lanes(h: &Hypothesis, xs: &[f32], ys: &[f32], zs: &[f32]) -> u32 {
    let (nx, ny, nz) = (h.n[0], h.n[1], h.n[2]);
    let (px, py, pz) = (h.p0[0], h.p0[1], h.p0[2]);
    let t = h.t2nn;
    let mut c = 0u32;
    for ((&x, &y), &z) in xs.iter().zip(ys).zip(zs) {
        let e = nx * (x - px) + ny * (y - py) + nz * (z - pz);
        c += (e * e <= t) as u32;
    }
    c
}

#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
pub(crate) fn count_avx2(h: &Hypothesis, xs: &[f32], ys: &[f32], zs: &[f32]) -> u32 {
    count_lanes(h, xs, ys, zs)
}

/// The CPU backend's selection: inlier counts of every hypothesis (vectorised),
/// MSAC costs only where the best count is tied — the same winner as
/// [`ransac_score`] + [`select`], computed faster. Returns (winner, its count).
pub fn score_and_select(params: &RansacParams, points: &[Vec4], hypotheses: &[Hypothesis]) -> Option<(u32, u32)> {
    score_and_select_with(&ScoredPoints::gather(params, points), &mut Vec::new(), hypotheses)
}

/// [`score_and_select`] on points already gathered into `sp`, with a reusable
/// counts buffer (allocation-free once it has held `hypotheses.len()`).
pub fn score_and_select_with(
    sp: &ScoredPoints,
    counts: &mut Vec<u32>,
    hypotheses: &[Hypothesis],
) -> Option<(u32, u32)> {
    // Branch and bound: a hypothesis is dropped as soon as its inliers so
    // far plus the points still to score fall short of the best complete
    // count, since it can then neither win nor tie. The winner, its count and
    // every tie are the same as scoring all in full (the dropped counts are
    // partial, and below the top).
    let best = std::sync::atomic::AtomicU32::new(0);
    counts.clear();
    counts.par_extend(hypotheses.par_iter().map(|h| {
        if h.valid == 0 {
            return 0;
        }
        let m = sp.xs.len();
        let mut c = 0u32;
        let mut done = 0usize;
        while done < m {
            let end = (done + BLOCK).min(m);
            c += sp.count_range(h, done, end);
            done = end;
            if ((c as usize + (m - done)) as u32) < best.load(std::sync::atomic::Ordering::Relaxed) {
                return c;
            }
        }
        best.fetch_max(c, std::sync::atomic::Ordering::Relaxed);
        c
    }));
    let top = hypotheses
        .iter()
        .zip(counts.iter())
        .filter(|(h, _)| h.valid != 0)
        .map(|(_, &c)| c)
        .max()?;
    let tied = |h: &u32| hypotheses[*h as usize].valid != 0 && counts[*h as usize] == top;
    let n = hypotheses.len() as u32;
    let first = (0..n).find(tied)?;
    let best = if (first + 1..n).any(|h| tied(&h)) {
        (0..n)
            .into_par_iter()
            .filter(tied)
            .map(|h| (sp.cost(&hypotheses[h as usize]), h))
            .min()?
            .1
    } else {
        first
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::uniform;

    /// The gathered columns hold sample j's point at j, for a subsample
    /// longer than one run of the parallel gather and for all points.
    #[test]
    fn gathered_samples_in_draw_order() {
        let pts: Vec<Vec4> = (0..5000)
            .map(|i| Vec4::new(i as f32, -(i as f32), 0.5 * i as f32, 1.0))
            .collect();
        for sample_points in [0, 3000] {
            let cfg = crate::soil::RansacConfig {
                sample_points,
                ..Default::default()
            };
            let params = crate::soil::ransac_params(&cfg, pts.len());
            let sp = ScoredPoints::gather(&params, &pts);
            let m = params.scored_points() as usize;
            assert_eq!((sp.xs.len(), sp.ys.len(), sp.zs.len()), (m, m, m));
            for j in 0..m {
                let p = pts[sample_index(&params, j as u32) as usize];
                assert_eq!((sp.xs[j], sp.ys[j], sp.zs[j]), (p.x, p.y, p.z), "sample {j}");
            }
        }
    }

    /// Branch and bound picks what full scoring picks: the same winner and
    /// count as `ransac_score` + `select`, on planes with outliers (large
    /// and small clouds, the small ones full of tied counts) and on pure noise.
    #[test]
    fn bounded_selection_equals_full_scoring() {
        let mut cases = 0;
        for seed in 0..24u64 {
            let n = [12usize, 40, 300, 5000][seed as usize % 4];
            let outliers = [0.0, 0.3, 0.7, 1.0][(seed / 4) as usize % 4];
            let pts: Vec<Vec4> = (0..n as u64)
                .map(|i| {
                    let (x, y) = (
                        uniform(seed, 3 * i) as f32 * 2.0 - 1.0,
                        uniform(seed, 3 * i + 1) as f32 * 2.0,
                    );
                    let z = if uniform(seed, 3 * i + 2) < outliers {
                        uniform(seed ^ 77, i) as f32 * 3.0
                    } else {
                        1.0 + 0.2 * x + 0.005 * (uniform(seed ^ 99, i) as f32 - 0.5)
                    };
                    Vec4::new(x, y, z, 1.0)
                })
                .collect();
            let cfg = crate::soil::RansacConfig {
                hypotheses: 200,
                sample_points: if n > 1000 { 2048 } else { 0 },
                seed: seed as u32,
                ..Default::default()
            };
            let params = crate::soil::ransac_params(&cfg, n);
            let mut hyps = vec![Hypothesis::default(); cfg.hypotheses as usize];
            crate::cpu::ransac_hypotheses::ransac_hypotheses(&params, &pts, &mut hyps);
            let (mut counts, mut costs) = (vec![0; hyps.len()], vec![0; hyps.len()]);
            ransac_score(&params, &pts, &hyps, &mut counts, &mut costs);
            let full = select(&hyps, &counts, &costs).map(|b| (b, counts[b as usize]));
            assert_eq!(score_and_select(&params, &pts, &hyps), full, "seed {seed}, {n} points");
            cases += full.is_some() as usize;
        }
        assert!(cases >= 20, "only {cases} cases had a winner");
    }
}
