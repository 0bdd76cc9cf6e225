//! CPU twin of `shaders/plane_solve.wgsl`: RANSAC's consensus test and the
//! least-squares refinement's solve as the GPU does them inside a frame's
//! one submission — f32, the shader's summation order (thread l adds
//! partials l, l + 256, …, then a halving tree) and its Jacobi rotations.
//! The CPU backend itself solves in f64 (`cpu::plane_fit::MomentSums::solve`);
//! the two planes agree to f32 rounding (`kernels_tests/plane_solve.rs`).
//!
//! Argument order = binding order: (params, best, partials, plane, state, args).

use crate::layout::{Hypothesis, Moments, PlaneSolveParams, PlaneState, NO_PLANE};

const WG: usize = 256;

fn scored_points(p: &PlaneSolveParams) -> u32 {
    if p.n_samples == 0 || p.n_samples >= p.n_points {
        p.n_points
    } else {
        p.n_samples
    }
}

/// `args_main`: ransac_score's grid (x over blocks of scored points, each
/// `WG · SCORE_PER` of them; y over hypotheses).
pub fn args(p: &PlaneSolveParams) -> [u32; 3] {
    [
        scored_points(p).div_ceil(WG as u32 * crate::cpu::ransac_score::SCORE_PER),
        if p.n_points < 3 { 0 } else { p.n_hypotheses },
        1,
    ]
}

/// `start`: the consensus test of ransac_score's winner `best`.
pub fn start(p: &PlaneSolveParams, best: &[u32]) -> PlaneState {
    let count = best[1];
    let ok = best[0] != u32::MAX && count >= 3 && count as f32 >= p.min_inlier_fraction * scored_points(p) as f32;
    PlaneState {
        plane: NO_PLANE,
        has_plane: 0,
        running: ok as u32,
        inliers: 0,
        hypothesis_inliers: count,
    }
}

/// The shader's `reduce`: (count, [Σx, Σy, Σz, Σxx, Σxy, Σxz, Σyy, Σyz, Σzz]).
pub fn reduce(p: &PlaneSolveParams, partials: &[Moments]) -> (u32, [f32; 9]) {
    let parts = (p.n_points as usize).div_ceil(WG).min(partials.len());
    let mut acc = [[0f32; 9]; WG];
    let mut cnt = [0u32; WG];
    for l in 0..WG {
        let mut j = l;
        while j < parts {
            let m = &partials[j];
            cnt[l] = cnt[l].wrapping_add(m.count);
            for (k, v) in [m.sx, m.sy, m.sz, m.sxx, m.sxy, m.sxz, m.syy, m.syz, m.szz]
                .into_iter()
                .enumerate()
            {
                acc[l][k] += v;
            }
            j += WG;
        }
    }
    let mut off = WG / 2;
    while off > 0 {
        for l in 0..off {
            for k in 0..9 {
                acc[l][k] += acc[l + off][k];
            }
            cnt[l] = cnt[l].wrapping_add(cnt[l + off]);
        }
        off /= 2;
    }
    (cnt[0], acc[0])
}

/// The shader's `jacobi`: (eigenvector, eigenvalue) per column, unsorted.
pub fn jacobi(m: [[f32; 3]; 3]) -> [([f32; 3], f32); 3] {
    let mut a = m;
    let mut v = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-30 {
            break;
        }
        for p in 0..2 {
            for q in p + 1..3 {
                if a[p][q].abs() < 1e-30 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let sign = if theta > 0.0 {
                    1.0
                } else if theta < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                let mut t = sign / (theta.abs() + (theta * theta + 1.0).sqrt());
                if theta == 0.0 {
                    t = 1.0;
                }
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..3 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..3 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    std::array::from_fn(|i| ([v[0][i], v[1][i], v[2][i]], a[i][i]))
}

/// `solve`: one refinement round. On success the plane goes into `state`
/// and its [`Hypothesis`] into `plane` (the next round's input); a
/// degenerate fit stops the rounds and keeps the last plane.
pub fn solve(p: &PlaneSolveParams, partials: &[Moments], plane: &mut Hypothesis, state: &mut PlaneState) {
    let (count, s) = reduce(p, partials);
    if state.running == 0 {
        return;
    }
    if count < 3 {
        state.running = 0;
        return;
    }
    let n = count as f32;
    let c = [s[0] / n, s[1] / n, s[2] / n];
    let c00 = s[3] / n - c[0] * c[0];
    let c01 = s[4] / n - c[0] * c[1];
    let c02 = s[5] / n - c[0] * c[2];
    let c11 = s[6] / n - c[1] * c[1];
    let c12 = s[7] / n - c[1] * c[2];
    let c22 = s[8] / n - c[2] * c[2];
    let e = jacobi([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]]);
    let (mut lo, mut hi) = (0, 0);
    for k in 1..3 {
        if e[k].1 < e[lo].1 {
            lo = k;
        }
        if e[k].1 >= e[hi].1 {
            hi = k;
        }
    }
    if lo == hi {
        hi = (lo + 2) % 3;
    }
    let mid = 3 - lo - hi;
    let scale = e[hi].1.abs().max(1e-30);
    let finite = e.iter().all(|x| x.1.is_finite() && x.1.abs() < 3e38);
    if !(e[mid].1 > 1e-6 * scale) || !finite {
        state.running = 0;
        return;
    }
    let v = e[lo].0;
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let nrm = [v[0] / l, v[1] / l, v[2] / l];
    let centroid = [c[0] + plane.p0[0], c[1] + plane.p0[1], c[2] + plane.p0[2]];
    let mut pl = [
        nrm[0],
        nrm[1],
        nrm[2],
        -(nrm[0] * centroid[0] + nrm[1] * centroid[1] + nrm[2] * centroid[2]),
    ];
    if pl[3] < 0.0 {
        pl = pl.map(|x| -x);
    }
    state.plane = pl;
    state.has_plane = 1;
    *plane = Hypothesis::from_plane(pl, p.threshold);
}

/// `finish`: the final plane's inlier count (or the no-plane sentinel).
pub fn finish(p: &PlaneSolveParams, partials: &[Moments], state: &mut PlaneState) {
    let (count, _) = reduce(p, partials);
    if state.has_plane != 0 {
        state.inliers = count;
    } else {
        state.plane = NO_PLANE;
    }
    state.running = 0;
}
