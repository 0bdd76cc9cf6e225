//! The pairing pass of the CPU clustering (`cpu::cluster`, its parent):
//! every voxel against its forward neighbours, in parallel, found row by
//! row by cursors over the voxels in key order, a run of voxels under one
//! root checked at once against each forward row. Generic over the key's
//! width: 64 bits when every voxel has one tag and small cells (a cheaper
//! walk), else 128.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use glam::Vec4;
use rayon::prelude::*;

use super::first_close;
use super::union_find::{find, union};
use super::voxel_grid::{box_gap2, Buckets, Row, EMPTY, MAX_ROWS};

/// A packed voxel key ordered by (tag, z, y, x), whose neighbour keys are
/// found by adding a [`Row`]'s offsets.
pub(super) trait WalkKey: Copy + Ord + Send + Sync {
    /// `self + off`, wrapping (a negative offset is its two's complement).
    fn add(self, off: Self) -> Self;
    /// The voxel's x cell.
    fn x(self) -> i32;
    /// Whether two keys lie in one (tag, z, y) row.
    fn same_row(self, other: Self) -> bool;
}

impl WalkKey for u128 {
    #[inline]
    fn add(self, off: Self) -> Self {
        self.wrapping_add(off)
    }
    #[inline]
    fn x(self) -> i32 {
        super::voxel_grid::unpack(self).0[0]
    }
    #[inline]
    fn same_row(self, other: Self) -> bool {
        self >> 32 == other >> 32
    }
}

impl WalkKey for u64 {
    #[inline]
    fn add(self, off: Self) -> Self {
        self.wrapping_add(off)
    }
    #[inline]
    fn x(self) -> i32 {
        super::voxel_grid::unpack64_x(self)
    }
    #[inline]
    fn same_row(self, other: Self) -> bool {
        self >> 21 == other >> 21
    }
}

/// What the pairing reads and joins.
pub(super) struct Pairing<'a> {
    pub points: &'a [Vec4],
    /// Points in rank order, and their copy when the points were copied.
    pub order: &'a [AtomicU32],
    pub packed: &'a [Vec4],
    /// Each rank's first position in `order` (one more at the end).
    pub start: &'a [u32],
    pub head: &'a Buckets,
    pub compact: &'a [bool],
    /// Per rank: the root of a whole voxel, else [`EMPTY`].
    pub whole: &'a [u32],
    pub parent: &'a [AtomicU32],
    /// Whether voxels are scanned over their spans (no sort by voxel).
    pub ranged: bool,
    pub origin: [f32; 3],
    pub edge: f64,
    pub r2: f32,
    /// κr² with room for rounding, in metres and in voxel edges.
    pub reach2: f64,
    pub reach_cells2: f64,
    pub pair_tests: &'a AtomicU64,
}

impl Pairing<'_> {
    #[inline]
    fn id(&self, a: usize) -> u32 {
        self.order[a].load(Ordering::Relaxed)
    }

    #[inline]
    fn at(&self, a: usize) -> Vec4 {
        if self.packed.is_empty() {
            self.points[self.id(a) as usize]
        } else {
            self.packed[a]
        }
    }

    /// Pair every voxel of `keys` (per rank: key and voxel) with its
    /// forward neighbours in `rows`: boxes farther apart than κr are
    /// skipped; two whole voxels already under one root are skipped, else
    /// joined on their first close pair; any other pair of voxels is tested
    /// exhaustively.
    pub(super) fn run<K: WalkKey>(&self, keys: &[(K, u32)], rows: &[Row<K>]) {
        const CHUNK: usize = 256;
        let (head, whole) = (self.head, self.whole);
        keys.par_chunks(CHUNK).enumerate().for_each(|(c, chunk)| {
            // Each row's cursor: the first rank whose key is at least the
            // row's lowest neighbour key of the voxel at hand.
            let mut cur = [0usize; MAX_ROWS];
            for (ri, row) in rows.iter().enumerate() {
                let low = chunk[0].0.add(row.low);
                cur[ri] = keys.partition_point(|k| k.0 < low);
            }
            let mut tests = 0u64;
            // A run: consecutive voxels of one row, all whole under one
            // kept root. A forward row whose voxels within reach of the
            // run all have that root too holds no pair to test for any
            // voxel of the run, so it is checked once for the whole run
            // (a surface's rows are mostly such runs) and the voxels are
            // walked only over the other rows. A forward row's window runs
            // from the first voxel's lowest neighbour key to the last's
            // highest, so it covers every voxel's; keeping a run to one row
            // only keeps the window tight.
            let mut j = 0;
            while j < chunk.len() {
                let r0 = c * CHUNK + j;
                let root = whole[r0];
                let first_key = chunk[j].0;
                let mut k = j + 1;
                if root != EMPTY && !f32::from_bits(head.keys[chunk[j].1 as usize].1).is_nan() {
                    while k < chunk.len() && whole[c * CHUNK + k] == root && chunk[k].0.same_row(first_key) {
                        k += 1;
                    }
                }
                let mut open = [true; MAX_ROWS];
                if root != EMPTY {
                    let last_key = chunk[k - 1].0;
                    for (ri, row) in rows.iter().enumerate() {
                        let (low, high) = (first_key.add(row.low), last_key.add(row.high));
                        let mut q = cur[ri];
                        while q < keys.len() && keys[q].0 < low {
                            q += 1;
                        }
                        cur[ri] = q;
                        while q < keys.len() && keys[q].0 <= high && whole[q] == root {
                            q += 1;
                        }
                        open[ri] = q < keys.len() && keys[q].0 <= high;
                    }
                }
                if open[..rows.len()].contains(&true) {
                    for (jj, &(key, v)) in chunk.iter().enumerate().take(k).skip(j) {
                        self.pair_voxel(keys, rows, &open, &mut cur, c * CHUNK + jj, key, v, &mut tests);
                    }
                }
                j = k;
            }
            self.pair_tests.fetch_add(tests, Ordering::Relaxed);
        });
    }

    /// Voxel `v` (rank `r`, key `key`) against its forward neighbours in
    /// the rows still `open`, each row's cursor in `cur`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn pair_voxel<K: WalkKey>(
        &self,
        keys: &[(K, u32)],
        rows: &[Row<K>],
        open: &[bool; MAX_ROWS],
        cur: &mut [usize; MAX_ROWS],
        r: usize,
        key: K,
        v: u32,
        tests: &mut u64,
    ) {
        let r2 = self.r2;
        let test = |a: Vec4, b: Vec4| {
            let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
            dx * dx + dy * dy + dz * dz < r2
        };
        let (head, parent, whole, start) = (self.head, self.parent, self.whole, self.start);
        let (edge, reach2, reach_cells2) = (self.edge, self.reach2, self.reach_cells2);
        let v = v as usize;
        let (cell, w) = head.keys[v];
        if f32::from_bits(w).is_nan() {
            return; // a NaN tag matches nothing (close's w test)
        }
        let (vlo, vhi, vcompact, vfirst) = (head.lo[v], head.hi[v], self.compact[v], head.first[v]);
        let rep_v = |i: u32| if vcompact { vfirst } else { i };
        // The gap, in voxel edges, from this voxel's points to the
        // cell `d` voxels away along each axis (d = −2..=2): a cell
        // whose gaps add up to more than κr holds no neighbour.
        let gaps = [0, 1, 2].map(|a| {
            let base = self.origin[a] as f64 + cell[a] as f64 * edge;
            let l = (vlo[a] as f64 - base) / edge;
            let h = (vhi[a] as f64 - base) / edge;
            [1.0 + l, l, 0.0, 1.0 - h, 2.0 - h].map(|g: f64| g.max(0.0).powi(2))
        });
        let (s0, e0) = (start[r] as usize, start[r + 1] as usize);
        for (ri, row) in rows.iter().enumerate() {
            if !open[ri] {
                continue; // every neighbour there has this voxel's root
            }
            let row_gap2 = gaps[1][(row.dy + 2) as usize] + gaps[2][(row.dz + 2) as usize];
            if row_gap2 > reach_cells2 {
                continue;
            }
            let (low, high) = (key.add(row.low), key.add(row.high));
            let mut q = cur[ri];
            while q < keys.len() && keys[q].0 < low {
                q += 1;
            }
            cur[ri] = q;
            while q < keys.len() && keys[q].0 <= high {
                let (qkey, u) = keys[q];
                let (vroot, uroot) = (whole[r], whole[q]);
                let (s1, e1) = (start[q] as usize, start[q + 1] as usize);
                q += 1;
                if vroot == uroot && vroot != EMPTY {
                    continue; // joined before this pass
                }
                let dx = qkey.x() - cell[0];
                if row_gap2 + gaps[0][(dx + 2) as usize] > reach_cells2 {
                    continue;
                }
                let u = u as usize;
                let (ulo, uhi) = (head.lo[u], head.hi[u]);
                if box_gap2(vlo, vhi, ulo, uhi) > reach2 {
                    continue;
                }
                let (ucompact, ufirst) = (self.compact[u], head.first[u]);
                if vroot != EMPTY && uroot != EMPTY {
                    // One close pair joins the two components, each
                    // stood for by its voxel's first point.
                    let (rv, ru) = (vfirst, ufirst);
                    if find(parent, rv) == find(parent, ru) {
                        continue;
                    }
                    let near = |pa: &Vec4| {
                        let c = [pa.x, pa.y, pa.z];
                        box_gap2(c, c, ulo, uhi) <= reach2
                    };
                    let close_pair = if self.ranged {
                        let of = |x: usize| {
                            let (f, l) = (head.first[x] as usize, head.last[x] as usize);
                            (f..=l)
                                .filter(move |&i| head.voxel_of[i] as usize == x)
                                .map(|i| self.points[i])
                        };
                        first_close(of(v).filter(near), || of(u), &test, tests)
                    } else {
                        let at = |a: usize| self.at(a);
                        first_close((s0..e0).map(at).filter(near), || (s1..e1).map(at), &test, tests)
                    };
                    if close_pair {
                        union(parent, rv, ru);
                    }
                } else {
                    let rep_u = |i: u32| if ucompact { ufirst } else { i };
                    for a in s0..e0 {
                        let pa = self.at(a);
                        for b in s1..e1 {
                            *tests += 1;
                            if test(pa, self.at(b)) {
                                union(parent, rep_v(self.id(a)), rep_u(self.id(b)));
                            }
                        }
                    }
                }
            }
        }
    }
}
