//! A cloud's valid points (w not ≤ 0: `cpu::plane_filter`'s mode 0) as x, y
//! and z columns with each point's index in the cloud, in runs: the valid
//! points of the cloud's run r of [`compact::CHUNK`] points are stored in
//! order from slot r·CHUNK. Each run is written by one task without
//! counting first, so the cloud stage writes them while it makes the
//! points (no pass of its own). RANSAC's hypotheses and scored subsample
//! read valid point i (thesis section 3.3.5, eqs. 3.9-3.10); its
//! refinement reads them in ranges; the residual pass reads them run by run.

use glam::Vec4;
use rayon::prelude::*;

use crate::compact::CHUNK;

/// The columns of the last fill. Its buffers keep the largest cloud's size
/// (a frame allocates nothing once they have held it).
#[derive(Default)]
pub struct ValidColumns {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// Each point's index in the cloud.
    idx: Vec<u32>,
    /// Valid points per run.
    counts: Vec<usize>,
    /// Index of each run's first valid point, then the total.
    starts: Vec<usize>,
}

/// The slots of one run: point k of the run's valid points goes to slot k.
pub struct Run<'a> {
    xs: &'a mut [f32],
    ys: &'a mut [f32],
    zs: &'a mut [f32],
    idx: &'a mut [u32],
    /// The cloud index of the run's first point.
    base: u32,
}

impl Run<'_> {
    /// Write `p`, the run's point `j`, at slot `k`, which must lie inside
    /// the run (`k` counts the valid points before it, so it is at most `j`).
    #[inline]
    pub fn put(&mut self, k: usize, p: Vec4, j: usize) {
        self.xs[k] = p.x;
        self.ys[k] = p.y;
        self.zs[k] = p.z;
        self.idx[k] = self.base + j as u32;
    }

    /// Write four valid points, the run's points `j..j + 4`, given as x, y
    /// and z lanes, at slots `k..k + 4` (`k` ≤ `j`); return `k + 4`.
    #[inline]
    pub fn put4(&mut self, k: usize, [x, y, z]: [Vec4; 3], j: usize) -> usize {
        x.write_to_slice(&mut self.xs[k..k + 4]);
        y.write_to_slice(&mut self.ys[k..k + 4]);
        z.write_to_slice(&mut self.zs[k..k + 4]);
        let i = self.base + j as u32;
        self.idx[k..k + 4].copy_from_slice(&[i, i + 1, i + 2, i + 3]);
        k + 4
    }

    /// Write the valid ones of `points` (the run's points from its point
    /// `j`) in order from slot `k`, the number of valid points before them;
    /// return the number after them. Every point is written at the next
    /// free slot, which advances only past a valid one: no branch on validity.
    #[inline]
    pub fn put_valid(&mut self, mut k: usize, points: &[Vec4], j: usize) -> usize {
        for (o, &p) in points.iter().enumerate() {
            self.put(k, p, j + o);
            k += valid(p) as usize;
        }
        k
    }
}

/// The valid test of [`ValidColumns`] (a NaN w is valid).
#[inline]
pub fn valid(p: Vec4) -> bool {
    !(p.w <= 0.0)
}

impl ValidColumns {
    /// Buffers for clouds of up to `n` points.
    pub fn with_capacity(n: usize) -> Self {
        let mut v = ValidColumns::default();
        v.grow(n);
        v
    }

    fn grow(&mut self, n: usize) {
        if self.xs.len() < n {
            for c in [&mut self.xs, &mut self.ys, &mut self.zs] {
                c.resize(n, 0.0);
            }
            self.idx.resize(n, 0);
        }
        let runs = n.div_ceil(CHUNK);
        self.counts.reserve(runs);
        self.starts.reserve(runs + 1);
    }

    /// The valid points of a cloud of `n` points (at most `u32::MAX`: their
    /// indices are `u32`, as on the GPU), run by run in parallel:
    /// `write(item, run)` stores run r's valid points, where `item` is
    /// `items`' r-th (one per run), and returns their number.
    pub fn fill_runs<I>(&mut self, n: usize, items: I, write: impl Fn(I::Item, Run<'_>) -> usize + Sync + Send)
    where
        I: IndexedParallelIterator,
    {
        self.grow(n);
        let runs = self.xs[..n]
            .par_chunks_mut(CHUNK)
            .zip(self.ys[..n].par_chunks_mut(CHUNK))
            .zip(self.zs[..n].par_chunks_mut(CHUNK))
            .zip(self.idx[..n].par_chunks_mut(CHUNK));
        items
            .zip(runs)
            .enumerate()
            .map(|(r, (item, (((xs, ys), zs), idx)))| {
                let cap = xs.len();
                let base = (r * CHUNK) as u32;
                let k = write(item, Run { xs, ys, zs, idx, base });
                k.min(cap)
            })
            .collect_into_vec(&mut self.counts);
        self.starts.clear();
        let mut total = 0;
        for &c in &self.counts {
            self.starts.push(total);
            total += c;
        }
        self.starts.push(total);
    }

    /// The valid points of `points`.
    pub fn fill(&mut self, points: &[Vec4]) {
        self.fill_runs(points.len(), points.par_chunks(CHUNK), |p, mut run| {
            run.put_valid(0, p, 0)
        });
    }

    /// The last fill's points, to read.
    pub fn view(&self) -> Columns<'_> {
        Columns {
            xs: &self.xs,
            ys: &self.ys,
            zs: &self.zs,
            idx: &self.idx,
            starts: if self.starts.is_empty() { &[0] } else { &self.starts },
        }
    }
}

/// A read-only view of [`ValidColumns`].
#[derive(Clone, Copy)]
pub struct Columns<'a> {
    xs: &'a [f32],
    ys: &'a [f32],
    zs: &'a [f32],
    idx: &'a [u32],
    starts: &'a [usize],
}

impl<'a> Columns<'a> {
    /// How many valid points.
    pub fn len(&self) -> usize {
        self.starts[self.starts.len() - 1]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// How many runs (the cloud's runs of [`CHUNK`] points).
    pub fn runs(&self) -> usize {
        self.starts.len() - 1
    }

    /// Run `r`'s (< `runs()`) valid points: x, y, z and cloud index.
    pub fn run(&self, r: usize) -> (&'a [f32], &'a [f32], &'a [f32], &'a [u32]) {
        let s = r * CHUNK..r * CHUNK + (self.starts[r + 1] - self.starts[r]);
        (
            &self.xs[s.clone()],
            &self.ys[s.clone()],
            &self.zs[s.clone()],
            &self.idx[s],
        )
    }

    /// The slot of valid point `i` (< `len()`): its run is the last whose
    /// first index is at most `i` (empty runs share their successor's).
    #[inline]
    fn slot(&self, i: usize) -> usize {
        let r = self.starts[1..].partition_point(|&s| s <= i);
        r * CHUNK + (i - self.starts[r])
    }

    /// Valid point `i` (< `len()`), w = 1.
    #[inline]
    pub fn point(&self, i: usize) -> Vec4 {
        let s = self.slot(i);
        Vec4::new(self.xs[s], self.ys[s], self.zs[s], 1.0)
    }

    /// `f` of the x, y and z columns of valid points `a..b` (`b` ≤ `len()`),
    /// copied into arrays when they span runs (then at most `N` points).
    #[inline]
    pub fn with_range<const N: usize, T>(&self, a: usize, b: usize, f: impl FnOnce(&[f32], &[f32], &[f32]) -> T) -> T {
        let b = b.min(self.len());
        if a >= b {
            return f(&[], &[], &[]);
        }
        let (s, last) = (self.slot(a), self.slot(b - 1));
        if last - s == b - 1 - a {
            return f(&self.xs[s..=last], &self.ys[s..=last], &self.zs[s..=last]);
        }
        let n = b - a;
        // ok: a caller's bug, never the data's (the refinement asks for N at most).
        assert!(n <= N, "with_range: {n} points span runs but the buffer holds {N}");
        let mut buf = [[0f32; N]; 3];
        let mut i = a;
        while i < b {
            // The rest of valid point i's run, or up to b.
            let r = self.starts[1..].partition_point(|&s| s <= i);
            let end = self.starts[r + 1].min(b);
            let from = r * CHUNK + (i - self.starts[r]);
            let to = from + (end - i);
            let k = i - a;
            buf[0][k..k + end - i].copy_from_slice(&self.xs[from..to]);
            buf[1][k..k + end - i].copy_from_slice(&self.ys[from..to]);
            buf[2][k..k + end - i].copy_from_slice(&self.zs[from..to]);
            i = end;
        }
        f(&buf[0][..n], &buf[1][..n], &buf[2][..n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud of `n` points whose validity follows `valid_at` (zero, negative and NaN w).
    fn cloud(n: usize, valid_at: impl Fn(usize) -> bool) -> Vec<Vec4> {
        (0..n)
            .map(|i| {
                let w = match (valid_at(i), i % 3) {
                    (true, 0) => f32::NAN,
                    (true, _) => 1.0,
                    (false, 0) => 0.0,
                    (false, _) => -1.0,
                };
                Vec4::new(i as f32, 0.5 * i as f32, -(i as f32), w)
            })
            .collect()
    }

    /// Valid point i is the cloud's i-th valid point, and a range of them
    /// is their columns, whether it lies in one run or spans several (with
    /// empty and full runs between): clouds that end inside a run and on
    /// its end, one that is all invalid, a smaller one after larger ones.
    #[test]
    fn valid_point_i_is_the_ith_valid_point() {
        const C: usize = CHUNK;
        type Pattern = (&'static str, fn(usize) -> bool);
        let patterns: [Pattern; 4] = [
            ("scattered", |i| i % 7 != 2 && i % 11 != 5),
            ("empty and full runs", |i| match i / C {
                1 => false,
                2 => true,
                _ => i % 5 == 0,
            }),
            ("none", |_| false),
            ("all", |_| true),
        ];
        let mut v = ValidColumns::default();
        for n in [4 * C + 17, 3 * C, C + 1, C, C - 1, 1, 0, 5] {
            for (name, valid_at) in patterns {
                let points = cloud(n, valid_at);
                v.fill(&points);
                let want: Vec<Vec4> = points.iter().copied().filter(|&p| valid(p)).collect();
                let cols = v.view();
                assert_eq!(cols.len(), want.len(), "{name}, {n} points");
                for (i, p) in want.iter().enumerate() {
                    assert_eq!(cols.point(i), p.truncate().extend(1.0), "{name}, {n} points, point {i}");
                }
                // Run by run: the same points in order, with their cloud indices.
                let index: Vec<u32> = (0..n as u32).filter(|&i| valid(points[i as usize])).collect();
                let (mut xs, mut idx) = (Vec::new(), Vec::new());
                assert_eq!(cols.runs(), n.div_ceil(C), "{name}, {n} points");
                for r in 0..cols.runs() {
                    let (x, _, _, i) = cols.run(r);
                    assert!(i.iter().all(|&i| i as usize / C == r), "{name}, {n} points, run {r}");
                    xs.extend_from_slice(x);
                    idx.extend_from_slice(i);
                }
                assert_eq!(idx, index, "{name}, {n} points");
                assert_eq!(xs, want.iter().map(|p| p.x).collect::<Vec<_>>(), "{name}, {n} points");
                // Ranges of 256 from every 97th point, and the last ones.
                let starts = (0..want.len()).step_by(97).chain(want.len().checked_sub(3));
                for a in starts {
                    let b = (a + 256).min(want.len());
                    let (xs, ys, zs) = cols.with_range::<256, _>(a, b, |x, y, z| (x.to_vec(), y.to_vec(), z.to_vec()));
                    let col = |f: fn(&Vec4) -> f32| want[a..b].iter().map(f).collect::<Vec<f32>>();
                    assert_eq!(xs, col(|p| p.x), "{name}, {n} points, x of {a}..{b}");
                    assert_eq!(ys, col(|p| p.y), "{name}, {n} points, y of {a}..{b}");
                    assert_eq!(zs, col(|p| p.z), "{name}, {n} points, z of {a}..{b}");
                }
            }
        }
    }
}
