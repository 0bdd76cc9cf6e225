//! A cloud's valid points (those `cpu::plane_filter::keep` keeps in its
//! mode 0: w not ≤ 0) in cloud order, as coordinate columns: RANSAC's
//! hypotheses and its scored subsample index them (thesis section 3.3.5,
//! eqs. 3.9-3.10), its least-squares refinement reads them in sequence.
//! Compacted in parallel (`crate::compact`) into buffers that keep
//! the largest cloud's length (a frame allocates nothing).

use glam::Vec4;

use crate::compact::{self, Sink};

/// The valid points of the last [`ValidPoints::fill`].
#[derive(Default)]
pub struct ValidPoints {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    counts: Vec<usize>,
    len: usize,
}

/// Where a run of valid points goes: the same range of each buffer.
struct Out<'a> {
    from: &'a [Vec4],
    xs: &'a mut [f32],
    ys: &'a mut [f32],
    zs: &'a mut [f32],
}

impl Sink for Out<'_> {
    fn split_at(self, k: usize) -> (Self, Self) {
        let (x0, x1) = self.xs.split_at_mut(k);
        let (y0, y1) = self.ys.split_at_mut(k);
        let (z0, z1) = self.zs.split_at_mut(k);
        let from = self.from;
        let half = |xs, ys, zs| Out { from, xs, ys, zs };
        (half(x0, y0, z0), half(x1, y1, z1))
    }

    fn put(&mut self, k: usize, i: usize) {
        let p = self.from[i];
        self.xs[k] = p.x;
        self.ys[k] = p.y;
        self.zs[k] = p.z;
    }

    /// Every point is written at the next free position, which advances
    /// only past a kept one (the next point overwrites one that is not):
    /// no branch on validity, which is scattered along an image row. The
    /// range keeps exactly as many points as this sink holds, so once those
    /// are written only points that are not kept remain, and are not written.
    fn put_kept(&mut self, start: usize, end: usize, keep: &impl Fn(usize) -> bool) {
        let len = self.xs.len();
        let (xs, ys, zs) = (&mut self.xs[..len], &mut self.ys[..len], &mut self.zs[..len]);
        let mut k = 0;
        for (i, p) in (start..end).zip(&self.from[start..end]) {
            if k < len {
                xs[k] = p.x;
                ys[k] = p.y;
                zs[k] = p.z;
            }
            k += keep(i) as usize;
        }
    }
}

impl ValidPoints {
    /// Buffers for clouds of up to `n` points.
    pub fn with_capacity(n: usize) -> Self {
        let mut v = ValidPoints::default();
        v.grow(n);
        v
    }

    fn grow(&mut self, n: usize) {
        if self.xs.len() < n {
            for c in [&mut self.xs, &mut self.ys, &mut self.zs] {
                c.resize(n, 0.0);
            }
        }
    }

    /// Take the valid points of `points`, in order. The valid points of
    /// each run of [`compact::CHUNK`] points may come counted (`counts`, as
    /// the cloud stage counts them); they are counted here when `None` or
    /// not one count per run.
    pub fn fill(&mut self, points: &[Vec4], counts: Option<&[usize]>) {
        self.grow(points.len());
        let keep = |i: usize| valid(&points[i]);
        self.len = match counts.filter(|c| c.len() == points.len().div_ceil(compact::CHUNK)) {
            Some(c) => {
                self.counts.clear();
                self.counts.extend_from_slice(c);
                c.iter().sum()
            }
            None => compact::count(points.len(), &keep, &mut self.counts),
        };
        debug_assert_eq!(self.len, points.iter().filter(|p| valid(p)).count());
        let out = Out {
            from: points,
            xs: &mut self.xs[..self.len],
            ys: &mut self.ys[..self.len],
            zs: &mut self.zs[..self.len],
        };
        compact::copy(points.len(), &self.counts, &keep, out);
    }

    /// Their x, y and z columns.
    pub fn columns(&self) -> (&[f32], &[f32], &[f32]) {
        (&self.xs[..self.len], &self.ys[..self.len], &self.zs[..self.len])
    }
}

/// `plane_filter::keep`'s test in mode 0 (a NaN w is kept).
#[inline]
fn valid(p: &Vec4) -> bool {
    !(p.w <= 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every valid point, in order, however the chunks
    /// split: the plane filter's mode 0 exactly (zero and negative w out,
    /// NaN in); a smaller cloud after a larger one leaves nothing of the
    /// larger behind; the same with the runs' counts given, and counted
    /// here when the counts given are not one per run.
    #[test]
    fn valid_points_in_order_across_chunks() {
        const C: usize = crate::compact::CHUNK;
        let mut v = ValidPoints::default();
        for n in [0, 1, C - 1, C, C + 1, 3 * C + 17, 5] {
            let cloud: Vec<Vec4> = (0..n)
                .map(|i| {
                    let w = match i % 7 {
                        0 => 0.0,
                        3 => f32::NAN,
                        5 => -1.0,
                        _ => 1.0 + (i % 3) as f32,
                    };
                    Vec4::new(i as f32, 2.0 * i as f32, 3.0 * i as f32, w)
                })
                .collect();
            let mode0 = crate::layout::PlaneFilterParams::default();
            let want: Vec<Vec4> = cloud
                .iter()
                .copied()
                .filter(|&p| crate::cpu::plane_filter::keep(&mode0, p))
                .collect();
            let counts: Vec<usize> = cloud.chunks(C).map(|c| c.iter().filter(|p| valid(p)).count()).collect();
            let short = &counts[..counts.len().saturating_sub(1)];
            for given in [None, Some(&counts[..]), Some(short)] {
                v.fill(&cloud, given);
                let (xs, ys, zs) = v.columns();
                assert_eq!(xs, &want.iter().map(|p| p.x).collect::<Vec<_>>()[..], "n {n}");
                assert_eq!(ys, &want.iter().map(|p| p.y).collect::<Vec<_>>()[..], "n {n}");
                assert_eq!(zs, &want.iter().map(|p| p.z).collect::<Vec<_>>()[..], "n {n}");
            }
        }
    }
}
