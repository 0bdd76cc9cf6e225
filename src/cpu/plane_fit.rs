//! CPU twin of `shaders/plane_fit.wgsl`, and the least-squares plane solve
//! both backends share.
//!
//! The kernel reduces the inliers of a plane (in [`Hypothesis`] form) to
//! moments about the plane's point `p0`, one [`Moments`] per workgroup of
//! 256 points (f32). The solve sums them in f64, forms the covariance about
//! the centroid and takes the eigenvector of its smallest eigenvalue as the
//! normal (total least squares: the thesis' "least squares regression" of
//! the refined model m̂, section 3.3.5, and of MHM's l_max, section 3.3.4).
//! The plane is returned as [a, b, c, d] with a unit normal oriented towards
//! the origin (the camera), so d ≥ 0.
//!
//! Argument order = binding order: (params, plane, points, partials).

use glam::Vec4;
use rayon::prelude::*;

use crate::columns::Columns;
use crate::layout::{Hypothesis, Moments};

/// Points per partial (the shader's workgroup size).
pub const CHUNK: usize = 256;

/// Moments summed in f64.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MomentSums {
    pub count: u64,
    /// Σx, Σy, Σz about `origin`.
    pub s: [f64; 3],
    /// Σxx, Σxy, Σxz, Σyy, Σyz, Σzz about `origin`.
    pub ss: [f64; 6],
    pub origin: [f64; 3],
}

impl MomentSums {
    fn add(&mut self, d: [f64; 3]) {
        self.count += 1;
        for k in 0..3 {
            self.s[k] += d[k];
        }
        self.ss[0] += d[0] * d[0];
        self.ss[1] += d[0] * d[1];
        self.ss[2] += d[0] * d[2];
        self.ss[3] += d[1] * d[1];
        self.ss[4] += d[1] * d[2];
        self.ss[5] += d[2] * d[2];
    }

    /// Sum the GPU's (or the twin's) f32 partials in f64.
    pub fn from_partials(partials: &[Moments], origin: [f32; 3]) -> MomentSums {
        let mut m = MomentSums {
            origin: origin.map(|v| v as f64),
            ..Default::default()
        };
        for p in partials {
            m.count += p.count as u64;
            for (k, v) in [p.sx, p.sy, p.sz].into_iter().enumerate() {
                m.s[k] += v as f64;
            }
            for (k, v) in [p.sxx, p.sxy, p.sxz, p.syy, p.syz, p.szz].into_iter().enumerate() {
                m.ss[k] += v as f64;
            }
        }
        m
    }

    /// The least-squares plane, `None` with fewer than 3 points or when they are collinear.
    pub fn solve(&self) -> Option<[f64; 4]> {
        if self.count < 3 {
            return None;
        }
        let n = self.count as f64;
        let c = [self.s[0] / n, self.s[1] / n, self.s[2] / n];
        let cov = [
            [
                self.ss[0] / n - c[0] * c[0],
                self.ss[1] / n - c[0] * c[1],
                self.ss[2] / n - c[0] * c[2],
            ],
            [0.0, self.ss[3] / n - c[1] * c[1], self.ss[4] / n - c[1] * c[2]],
            [0.0, 0.0, self.ss[5] / n - c[2] * c[2]],
        ];
        let cov = [
            cov[0],
            [cov[0][1], cov[1][1], cov[1][2]],
            [cov[0][2], cov[1][2], cov[2][2]],
        ];
        let (vals, vecs) = sym3_eigen(cov);
        // vals ascending; the middle one must be clearly positive (not collinear).
        let scale = vals[2].abs().max(1e-30);
        if !(vals[1] > 1e-9 * scale) || !vals.iter().all(|v| v.is_finite()) {
            return None;
        }
        let nrm = vecs[0];
        let centroid = [c[0] + self.origin[0], c[1] + self.origin[1], c[2] + self.origin[2]];
        let mut plane = [
            nrm[0],
            nrm[1],
            nrm[2],
            -(nrm[0] * centroid[0] + nrm[1] * centroid[1] + nrm[2] * centroid[2]),
        ];
        if plane[3] < 0.0 {
            plane = plane.map(|v| -v);
        }
        Some(plane)
    }
}

/// Eigenvalues (ascending) and unit eigenvectors of a symmetric 3x3 matrix, by Jacobi rotations.
pub fn sym3_eigen(m: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    sym_eigen(m)
}

/// Eigenvalues (ascending) and unit eigenvectors of a symmetric NxN matrix,
/// by cyclic Jacobi rotations (at most 50 sweeps).
pub fn sym_eigen<const N: usize>(m: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut a = m;
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..50 {
        let off: f64 = (0..N)
            .flat_map(|p| (p + 1..N).map(move |q| (p, q)))
            .map(|(p, q)| a[p][q].abs())
            .sum();
        if off < 1e-300 {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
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
    let mut idx: [usize; N] = std::array::from_fn(|i| i);
    idx.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = idx.map(|i| a[i][i]);
    let vecs = idx.map(|i| {
        let e: [f64; N] = std::array::from_fn(|r| v[r][i]);
        let l = e.iter().map(|x| x * x).sum::<f64>().sqrt();
        e.map(|x| x / l)
    });
    (vals, vecs)
}

/// The kernel's partials: one [`Moments`] per 256 points, f32 sums of the
/// inliers' offsets from `plane.p0`.
pub fn plane_fit(plane: &Hypothesis, points: &[Vec4], partials: &mut Vec<Moments>) {
    partials.clear();
    partials.par_extend(points.par_chunks(CHUNK).map(|chunk| {
        let mut m = Moments::default();
        let mut count = 0u32;
        let (nx, ny, nz) = (plane.n[0], plane.n[1], plane.n[2]);
        let (px, py, pz) = (plane.p0[0], plane.p0[1], plane.p0[2]);
        for p in chunk {
            let d = [p.x - px, p.y - py, p.z - pz];
            let e = nx * d[0] + ny * d[1] + nz * d[2];
            // The inlier test of `ransac_score::test`, and a valid point.
            let inl = (e * e <= plane.t2nn) & (p.w > 0.0);
            let w = inl as u32 as f32;
            count += inl as u32;
            m.add_offset([d[0] * w, d[1] * w, d[2] * w]);
        }
        m.count = count;
        m
    }));
}

/// The CPU backend's reduction: the kernel's f32 partials (branch-free, per
/// 256 points) summed in f64 — the same arithmetic as the GPU path.
pub fn inlier_moments(plane: &Hypothesis, points: &[Vec4]) -> MomentSums {
    let mut parts = Vec::new();
    plane_fit(plane, points, &mut parts);
    MomentSums::from_partials(&parts, plane.p0)
}

/// [`inlier_moments`] of a cloud's valid points given as coordinate
/// columns: the CPU backend's refinement. The same per-256-point f32
/// partials (256 consecutive valid points each, whatever runs they lie
/// in), each summed in 8 interleaved lanes (so the loop vectorises, 8 wide
/// on AVX2) instead of in point order: a different f32 rounding, well
/// inside the tolerance the twins are held to.
pub fn inlier_moments_columns(plane: &Hypothesis, cols: Columns<'_>, parts: &mut Vec<Moments>) -> MomentSums {
    parts.clear();
    parts.par_extend(per_chunk(plane, cols, chunk_moments, chunk_moments_avx2));
    MomentSums::from_partials(parts, plane.p0)
}

/// The count of [`inlier_moments_columns`] alone: the same inlier test
/// (RANSAC's scoring count, whose `e` is `lanes`'), counted in parallel
/// over the same chunks.
pub fn inliers_columns(plane: &Hypothesis, cols: Columns<'_>) -> u64 {
    use super::ransac_score::{count_avx2, count_lanes};
    per_chunk(plane, cols, count_lanes, count_avx2).map(u64::from).sum()
}

type ChunkFn<T> = fn(&Hypothesis, &[f32], &[f32], &[f32]) -> T;

/// `plain` (or `avx2` where the CPU has AVX2) of every [`CHUNK`] of the
/// valid points, in parallel, in chunk order.
fn per_chunk<'a, T: Send + 'a>(
    plane: &'a Hypothesis,
    cols: Columns<'a>,
    plain: ChunkFn<T>,
    avx2: unsafe fn(&Hypothesis, &[f32], &[f32], &[f32]) -> T,
) -> impl IndexedParallelIterator<Item = T> + 'a {
    #[cfg(target_arch = "x86_64")]
    let has_avx2 = std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let (has_avx2, _) = (false, avx2);
    (0..cols.len().div_ceil(CHUNK))
        .into_par_iter()
        .with_min_len(16)
        .map(move |c| {
            cols.with_range::<CHUNK, T>(c * CHUNK, (c + 1) * CHUNK, |x, y, z| {
                if has_avx2 {
                    // SAFETY: `avx2` is called only when the CPU has AVX2.
                    return unsafe { avx2(plane, x, y, z) };
                }
                plain(plane, x, y, z)
            })
        })
}

#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn chunk_moments_avx2(plane: &Hypothesis, xs: &[f32], ys: &[f32], zs: &[f32]) -> Moments {
    chunk_moments(plane, xs, ys, zs)
}

/// Eight points, one per lane, into the lane sums `a`, each weighted by
/// `live` (1, or 0 for padding) times its inlier test.
#[inline(always)]
fn lanes(a: &mut [[f32; 8]; 10], plane: &Hypothesis, x: &[f32], y: &[f32], z: &[f32], live: &[f32; 8]) {
    let (nx, ny, nz) = (plane.n[0], plane.n[1], plane.n[2]);
    let (px, py, pz) = (plane.p0[0], plane.p0[1], plane.p0[2]);
    let (x, y, z) = (&x[..8], &y[..8], &z[..8]);
    for l in 0..8 {
        let (dx, dy, dz) = (x[l] - px, y[l] - py, z[l] - pz);
        let e = nx * dx + ny * dy + nz * dz;
        let w = (e * e <= plane.t2nn) as u32 as f32 * live[l];
        let (dx, dy, dz) = (dx * w, dy * w, dz * w);
        a[0][l] += w;
        a[1][l] += dx;
        a[2][l] += dy;
        a[3][l] += dz;
        a[4][l] += dx * dx;
        a[5][l] += dx * dy;
        a[6][l] += dx * dz;
        a[7][l] += dy * dy;
        a[8][l] += dy * dz;
        a[9][l] += dz * dz;
    }
}

#[inline(always)]
fn chunk_moments(plane: &Hypothesis, xs: &[f32], ys: &[f32], zs: &[f32]) -> Moments {
    const L: usize = 8;
    let mut a = [[0f32; L]; 10];
    let n = xs.len().min(ys.len()).min(zs.len());
    let full = n / L * L;
    let all = [1f32; L];
    for ((x, y), z) in xs[..full]
        .chunks_exact(L)
        .zip(ys[..full].chunks_exact(L))
        .zip(zs[..full].chunks_exact(L))
    {
        lanes(&mut a, plane, x, y, z, &all);
    }
    if full < n {
        // The remainder, padded; its dead lanes weigh 0.
        let (mut x, mut y, mut z, mut live) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L]);
        for (l, k) in (full..n).enumerate() {
            (x[l], y[l], z[l], live[l]) = (xs[k], ys[k], zs[k], 1.0);
        }
        lanes(&mut a, plane, &x, &y, &z, &live);
    }
    let s = a.map(|v| ((v[0] + v[4]) + (v[2] + v[6])) + ((v[1] + v[5]) + (v[3] + v[7])));
    Moments {
        count: s[0] as u32,
        sx: s[1],
        sy: s[2],
        sz: s[3],
        sxx: s[4],
        sxy: s[5],
        sxz: s[6],
        syy: s[7],
        syz: s[8],
        szz: s[9],
        ..Default::default()
    }
}

/// Least-squares plane of a set of points (MHM's group members).
pub fn fit_points(points: impl Iterator<Item = Vec4>, origin: [f32; 3]) -> MomentSums {
    let o = origin.map(|v| v as f64);
    let mut m = MomentSums {
        origin: o,
        ..Default::default()
    };
    for p in points {
        m.add([p.x as f64 - o[0], p.y as f64 - o[1], p.z as f64 - o[2]]);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::columns::ValidColumns;

    /// Valid points of a cloud laid out in `xs`, `ys`, `zs`, every
    /// `gap`-th point of the cloud invalid (none when 0): its columns.
    fn columns(xs: &[f32], ys: &[f32], zs: &[f32], gap: usize) -> ValidColumns {
        let mut cloud = Vec::new();
        for i in 0..xs.len() {
            if gap > 0 && i % gap == 0 {
                cloud.push(Vec4::ZERO);
            }
            cloud.push(Vec4::new(xs[i], ys[i], zs[i], 1.0));
        }
        let mut v = ValidColumns::default();
        v.fill(&cloud);
        v
    }

    /// The count-only pass counts what the moments count: a tilted plane
    /// with outliers and points near the threshold, over lengths that end
    /// inside a chunk and inside a lane group. And the moments of valid
    /// points in runs (invalid points between them, so chunks of 256 valid
    /// points span runs) are those of the same points in one column, bit
    /// for bit: each partial sums the same 256 points in the same lanes.
    #[test]
    fn inlier_count_is_the_moments_count() {
        let h = Hypothesis::from_plane([0.1, -0.2, 0.97, -1.1], 0.01);
        let mut parts = Vec::new();
        let c = crate::compact::CHUNK;
        for n in [0usize, 5, CHUNK, 3 * CHUNK + 13, 20_011, 2 * c + 1001] {
            let (mut xs, mut ys, mut zs) = (Vec::new(), Vec::new(), Vec::new());
            for i in 0..n {
                let (x, y) = ((i % 97) as f32 * 0.01, (i / 97) as f32 * 0.01);
                // Heights from −2 to +2 thresholds, with a few far off.
                let e = ((i * 7919) % 401) as f32 / 100.0 - 2.0;
                let off = if i % 13 == 0 { 0.3 } else { 0.01 * e };
                xs.push(x);
                ys.push(y);
                zs.push((1.1 - 0.1 * x + 0.2 * y) / 0.97 + off);
            }
            let one = columns(&xs, &ys, &zs, 0);
            let want = inlier_moments_columns(&h, one.view(), &mut parts);
            assert_eq!(inliers_columns(&h, one.view()), want.count, "{n} points");
            assert!(
                n < 1000 || (want.count > n as u64 / 3 && want.count < n as u64),
                "{want:?} of {n}"
            );
            // In one column: the kernel's partials of each 256 in order.
            let plain: Vec<Moments> = (0..n.div_ceil(CHUNK))
                .map(|k| {
                    let r = k * CHUNK..((k + 1) * CHUNK).min(n);
                    chunk_moments(&h, &xs[r.clone()], &ys[r.clone()], &zs[r])
                })
                .collect();
            assert_eq!(want, MomentSums::from_partials(&plain, h.p0), "{n} points");
            let runs = columns(&xs, &ys, &zs, 1000);
            assert_eq!(
                inlier_moments_columns(&h, runs.view(), &mut parts),
                want,
                "{n} points in runs"
            );
            assert_eq!(inliers_columns(&h, runs.view()), want.count, "{n} points in runs");
        }
        // On the threshold exactly (e² = t²·|n|² = 0.25): an inlier.
        let h = Hypothesis {
            n: [0.0, 0.0, 1.0],
            p0: [0.0; 3],
            t2nn: 0.25,
            valid: 1,
            ..Default::default()
        };
        let zs: Vec<f32> = [0.5f32, -0.5, 0.5f32.next_up(), (-0.5f32).next_down(), 0.0].repeat(3);
        let xs = vec![0.25; zs.len()];
        let cols = columns(&xs, &xs, &zs, 0);
        assert_eq!(inliers_columns(&h, cols.view()), 9);
        assert_eq!(inlier_moments_columns(&h, cols.view(), &mut parts).count, 9);
    }

    #[test]
    fn eigen_of_a_known_matrix() {
        let (vals, vecs) = sym3_eigen([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]]);
        assert!((vals[0] - 1.0).abs() < 1e-12 && (vals[1] - 3.0).abs() < 1e-12 && (vals[2] - 5.0).abs() < 1e-12);
        let v = vecs[0];
        assert!((v[0].abs() - 0.5f64.sqrt()).abs() < 1e-12 && (v[0] + v[1]).abs() < 1e-12);
    }

    #[test]
    fn fits_a_tilted_plane_and_refuses_a_line() {
        // z = 0.1 x + 0.2 y + 1 (camera 1 m above looking down -> d > 0 orientation).
        let pts: Vec<Vec4> = (0..100)
            .map(|i| {
                let (x, y) = ((i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1);
                Vec4::new(x, y, 0.1 * x + 0.2 * y + 1.0, 1.0)
            })
            .collect();
        let p = fit_points(pts.iter().copied(), [0.0; 3]).solve().unwrap();
        let k = (0.1f64 * 0.1 + 0.2 * 0.2 + 1.0).sqrt();
        let want = [0.1 / k, 0.2 / k, -1.0 / k, 1.0 / k];
        for i in 0..4 {
            assert!((p[i] - want[i]).abs() < 1e-6, "{p:?} vs {want:?}");
        }
        let line: Vec<Vec4> = (0..10).map(|i| Vec4::new(i as f32, 2.0 * i as f32, 1.0, 1.0)).collect();
        assert!(fit_points(line.into_iter(), [0.0; 3]).solve().is_none());
        assert!(fit_points(pts[..2].iter().copied(), [0.0; 3]).solve().is_none());
    }
}
