//! The voxel grid under the CPU clustering (`cpu::cluster`, its parent): points
//! bucketed into voxels by an open-addressing table ([`Buckets`]), voxel
//! keys packed into one number ordered by (tag, z, y, x) ([`pack`]), and
//! the forward neighbour rows a cursor walks in that order
//! ([`forward_rows`]). Shared by no kernel: the shader hashes its own grid.

use glam::Vec4;

use crate::error::{Error, Result};

/// Voxel coordinates the CPU twin holds per axis (the cloud's extent over
/// the voxel edge); a wider cloud, or a smaller κr, is an error naming both.
pub const MAX_CPU_CELLS: f64 = (1u64 << 30) as f64;

pub(crate) const EMPTY: u32 = u32::MAX;

/// A voxel's key: its cell and the w (box tag) bits of its points, so a
/// voxel never mixes tags and [`close`]'s `w` test holds inside it.
pub(crate) type Key = ([i32; 3], u32);

/// Voxels numbered in order of first appearance over a run of points: each
/// voxel's key, count, first (smallest) point and bounding box; each point's
/// voxel. An open-addressing table that starts small and doubles while the
/// voxels fill half of it, so it stays in cache (a dense cloud has ~20
/// points a voxel).
#[derive(Default)]
pub(crate) struct Buckets {
    pub(crate) table: Vec<u32>,
    pub(crate) mask: usize,
    pub(crate) most: usize,
    pub(crate) keys: Vec<Key>,
    pub(crate) count: Vec<u32>,
    pub(crate) first: Vec<u32>,
    /// Each voxel's last (largest) point.
    pub(crate) last: Vec<u32>,
    pub(crate) lo: Vec<[f32; 3]>,
    pub(crate) hi: Vec<[f32; 3]>,
    pub(crate) voxel_of: Vec<u32>,
    /// A voxel number per voxel of another run ([`Buckets::absorb`]).
    pub(crate) map: Vec<u32>,
    /// Each voxel's count before the last `absorb` (this run's own points).
    pub(crate) before: Vec<u32>,
}

impl Buckets {
    /// Empty, for up to `n` points in about `voxels` voxels (the table
    /// starts at twice that, or 4096 slots, so it seldom has to grow).
    pub(crate) fn clear(&mut self, n: usize, voxels: usize) {
        self.reserve(n);
        self.most = (2 * n).next_power_of_two().max(16);
        self.mask = self.most.min((2 * voxels).next_power_of_two().max(4096)) - 1;
        self.table[..=self.mask].fill(EMPTY);
        for v in [&mut self.count, &mut self.first, &mut self.last, &mut self.voxel_of] {
            v.clear();
        }
        self.keys.clear();
        self.lo.clear();
        self.hi.clear();
    }

    /// Room for runs of up to `n` points.
    pub(crate) fn reserve(&mut self, n: usize) {
        let slots = (2 * n).next_power_of_two().max(16);
        if self.table.len() < slots {
            self.table.resize(slots, EMPTY);
        }
        for v in [
            &mut self.count,
            &mut self.first,
            &mut self.last,
            &mut self.voxel_of,
            &mut self.map,
            &mut self.before,
        ] {
            v.reserve(n.saturating_sub(v.len()));
        }
        self.keys.reserve(n.saturating_sub(self.keys.len()));
        self.lo.reserve(n.saturating_sub(self.lo.len()));
        self.hi.reserve(n.saturating_sub(self.hi.len()));
    }

    /// The number of voxel `k`, added (empty, first point `i`, box at `c`)
    /// when new. The lookup is small enough to inline into the bucketing
    /// loop; a new voxel is added out of line.
    #[inline]
    fn voxel(&mut self, k: Key, i: u32, c: [f32; 3]) -> u32 {
        let mut s = slot_of(k, self.mask);
        loop {
            let v = self.table[s];
            if v == EMPTY {
                return self.insert(k, i, c);
            }
            if self.keys[v as usize] == k {
                return v;
            }
            s = (s + 1) & self.mask;
        }
    }

    /// Add voxel `k`, not in the table, growing the table first when the
    /// voxels would fill more than half of it.
    #[inline(never)]
    fn insert(&mut self, k: Key, i: u32, c: [f32; 3]) -> u32 {
        if 2 * (self.keys.len() + 1) > self.mask + 1 && self.mask + 1 < self.most {
            self.mask = 2 * self.mask + 1;
            self.table[..=self.mask].fill(EMPTY);
            for (v, &key) in self.keys.iter().enumerate() {
                let s = self.free_slot(key);
                self.table[s] = v as u32;
            }
        }
        let s = self.free_slot(k);
        let v = self.keys.len() as u32;
        self.table[s] = v;
        self.keys.push(k);
        self.count.push(0);
        self.first.push(i);
        self.last.push(i);
        self.lo.push(c);
        self.hi.push(c);
        v
    }

    /// The first empty slot on `k`'s probe sequence.
    fn free_slot(&self, k: Key) -> usize {
        let mut s = slot_of(k, self.mask);
        while self.table[s] != EMPTY {
            s = (s + 1) & self.mask;
        }
        s
    }

    /// Bucket `points`, the cloud's points from index `at` on, into voxels
    /// of edge `edge` from `origin`.
    pub(crate) fn bucket(
        &mut self,
        points: &[Vec4],
        at: usize,
        origin: [f32; 3],
        edge: f64,
        tolerance: f32,
    ) -> Result<()> {
        let inv = 1.0 / edge;
        let o = origin.map(|c| c as f64);
        let cell = |c: f32, a: usize| (c as f64 - o[a]) * inv;
        // floor(t) lies in [0, MAX) exactly when t does, and there
        // truncation is the floor (no call to libm's floor per axis). The
        // cell is monotone in the coordinate, so the cloud's extent tells
        // whether every point's cells lie there; if not, the first point
        // outside (or not finite) is found for the error.
        let inside = |t: f64| (0.0..MAX_CPU_CELLS).contains(&t);
        let (lo, hi, finite) = extent(points);
        if !(finite && (0..3).all(|a| inside(cell(lo[a], a)) && inside(cell(hi[a], a)))) {
            for (k, p) in points.iter().enumerate() {
                for (a, c) in [p.x, p.y, p.z].into_iter().enumerate() {
                    if !inside(cell(c, a)) {
                        return Err(outside_grid(at + k, a, c, cell(c, a), edge, tolerance));
                    }
                }
            }
        }
        // An organised cloud's neighbours in order mostly share a voxel, so
        // the last voxel is tried before the table, and a run of points in
        // one voxel is summed (count, box) before it is stored. The keys of
        // a block of points are computed first, in a loop without branches
        // (vectorised), and compared as one 128-bit value each.
        const BLOCK: usize = 256;
        let mut keys = [[0u32; 4]; BLOCK];
        let none = [u32::MAX; 4]; // no cell is 2^32 − 1
        let (mut last, mut v) = (none, EMPTY);
        let (mut run, mut lo, mut hi) = (0u32, Vec4::ZERO, Vec4::ZERO);
        for (b, block) in points.chunks(BLOCK).enumerate() {
            for (key, p) in keys.iter_mut().zip(block) {
                // SAFETY: every point's cell lies in [0, 2^30) (checked above),
                // so its truncation is an i32.
                let t = |c: f32, a: usize| unsafe { cell(c, a).to_int_unchecked::<i32>() } as u32;
                *key = [t(p.x, 0), t(p.y, 1), t(p.z, 2), p.w.to_bits()];
            }
            for (k, (&key, p)) in keys.iter().zip(block).enumerate() {
                if key != last {
                    let i = (at + b * BLOCK + k) as u32;
                    if v != EMPTY {
                        self.add_run(v, run, lo, hi, i - 1);
                    }
                    let c = [p.x, p.y, p.z];
                    let cell = [key[0] as i32, key[1] as i32, key[2] as i32];
                    (last, v) = (key, self.voxel((cell, key[3]), i, c));
                    (run, lo, hi) = (0, *p, *p);
                }
                run += 1;
                // Plain selects (minps, maxps): the points are finite (checked above).
                lo = lo.min(*p);
                hi = hi.max(*p);
                self.voxel_of.push(v);
            }
        }
        if v != EMPTY {
            self.add_run(v, run, lo, hi, (at + points.len()) as u32 - 1);
        }
        Ok(())
    }

    /// Add a run of `n` points with box `lo..hi`, ending at point `end`, to
    /// voxel `v`.
    #[inline]
    fn add_run(&mut self, v: u32, n: u32, lo: Vec4, hi: Vec4, end: u32) {
        let v = v as usize;
        self.count[v] += n;
        self.last[v] = end;
        let (l, h) = (&mut self.lo[v], &mut self.hi[v]);
        for a in 0..3 {
            l[a] = l[a].min(lo[a]);
            h[a] = h[a].max(hi[a]);
        }
    }

    /// Take in the voxels of `later`, a run of the points after this one's:
    /// its voxels numbered after this one's, its points' voxels appended.
    pub(crate) fn absorb(&mut self, later: &Buckets) {
        let mut map = std::mem::take(&mut self.map);
        map.clear();
        self.before.clear();
        self.before.extend_from_slice(&self.count);
        for v in 0..later.keys.len() {
            let g = self.voxel(later.keys[v], later.first[v], later.lo[v]);
            let gi = g as usize;
            self.count[gi] += later.count[v];
            self.last[gi] = later.last[v];
            for a in 0..3 {
                self.lo[gi][a] = self.lo[gi][a].min(later.lo[v][a]);
                self.hi[gi][a] = self.hi[gi][a].max(later.hi[v][a]);
            }
            map.push(g);
        }
        self.voxel_of.extend(later.voxel_of.iter().map(|&v| map[v as usize]));
        self.before.resize(self.keys.len(), 0);
        self.map = map;
    }
}

#[inline]
fn slot_of(k: Key, mask: usize) -> usize {
    let h = (k.0[0] as u32 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (k.0[1] as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k.0[2] as u32 as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ (k.1 as u64).wrapping_mul(0x27D4_EB2F_1656_67C5);
    ((h ^ (h >> 29)) as usize) & mask
}

/// The points' bounding box, and whether every coordinate is finite (SIMD
/// lanes; a NaN is caught by the second).
fn extent(points: &[Vec4]) -> ([f32; 3], [f32; 3], bool) {
    use glam::Vec3A;
    let (mut lo, mut hi, mut finite) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY, true);
    for p in points {
        let c = Vec3A::from_vec4(*p);
        lo = lo.min(c);
        hi = hi.max(c);
        finite &= c.is_finite();
    }
    (lo.to_array(), hi.to_array(), finite)
}

/// Squared distance between two boxes (0 when they overlap), in f64.
#[inline]
pub(crate) fn box_gap2(alo: [f32; 3], ahi: [f32; 3], blo: [f32; 3], bhi: [f32; 3]) -> f64 {
    (0..3)
        .map(|k| {
            let g = (blo[k] as f64 - ahi[k] as f64)
                .max(alo[k] as f64 - bhi[k] as f64)
                .max(0.0);
            g * g
        })
        .sum()
}

/// The error for point `i` whose coordinate `c` along `axis` lies `t`
/// voxels from the origin, outside the grid (or is not finite).
#[cold]
fn outside_grid(i: usize, axis: usize, c: f32, t: f64, edge: f64, tolerance: f32) -> Error {
    if c.is_finite() {
        Error::Frame(format!(
            "cluster: point {i} lies {t:.1e} voxels from the grid's origin along {}; the CPU grid \
             holds {MAX_CPU_CELLS:.0} voxels a side, each {edge:.1e} m \
             (κr = {tolerance:e} m): raise the tolerance",
            ["x", "y", "z"][axis]
        ))
    } else {
        Error::Frame(format!("cluster: point {i} is not finite ({c})"))
    }
}

/// Cell coordinates are biased by this in a packed key, so that a neighbour
/// row's lowest key (x − 2, y − 2, z) never borrows from the next field.
const BIAS: i32 = 4;

/// A voxel's key as one number ordered by (tag, z, y, x).
#[inline]
pub(crate) fn pack(k: Key) -> u128 {
    let ([x, y, z], w) = k;
    ((w as u128) << 96)
        | (((z + BIAS) as u32 as u128) << 64)
        | (((y + BIAS) as u32 as u128) << 32)
        | ((x + BIAS) as u32 as u128)
}

#[inline]
pub(crate) fn unpack(k: u128) -> ([i32; 3], u32) {
    let f = |s: u32| (((k >> s) as u32) as i32) - BIAS;
    ([f(0), f(32), f(64)], (k >> 96) as u32)
}

/// Cells per axis under which a voxel key packs into 64 bits ([`pack64`]):
/// 21 bits an axis, less room for the bias and a neighbour's offset.
pub(crate) const SHORT_CELLS: i32 = (1 << 21) - 2 * BIAS;

const FIELD: u64 = (1 << 21) - 1;

/// A voxel's cell (each axis in `0..SHORT_CELLS`) as one number ordered by
/// (z, y, x), for clouds whose voxels all have one tag.
#[inline]
pub(crate) fn pack64(c: [i32; 3]) -> u64 {
    let f = |a: usize| (c[a] + BIAS) as u64;
    (f(2) << 42) | (f(1) << 21) | f(0)
}

#[inline]
pub(crate) fn unpack64_x(k: u64) -> i32 {
    (k & FIELD) as i32 - BIAS
}

/// The most forward neighbour rows: reach 2 has 2·5 + 2 + 1 = 13.
pub(crate) const MAX_ROWS: usize = 13;

/// One forward neighbour row: its (dy, dz) and the key offsets of its lowest
/// and highest neighbour cell.
#[derive(Clone, Copy, Default)]
pub(crate) struct Row<K> {
    pub(crate) dy: i32,
    pub(crate) dz: i32,
    pub(crate) low: K,
    pub(crate) high: K,
}

/// The key offset of a cell (dx, dy, dz) away, in [`pack`]'s keys.
pub(crate) fn offset128(dx: i32, dy: i32, dz: i32) -> u128 {
    (((dz as i128) << 64) + ((dy as i128) << 32) + dx as i128) as u128
}

/// The same in [`pack64`]'s keys.
pub(crate) fn offset64(dx: i32, dy: i32, dz: i32) -> u64 {
    (((dz as i64) << 42) + ((dy as i64) << 21) + dx as i64) as u64
}

/// The rows of forward neighbours within `reach` voxels per axis, in the
/// (z, y, x) order of their keys: the voxel's own row (x + 1..=reach), the
/// rows above it in y (dz = 0, dy = 1..=reach) and the planes above in z
/// (dz = 1..=reach, every dy), each row x − reach..=x + reach. Offsets
/// (`off`: [`offset128`] or [`offset64`]) are added to a packed key with
/// wrapping arithmetic (a negative offset is its two's complement), exact
/// because the fields never borrow ([`BIAS`]). A fixed array and its length
/// (the frame allocates nothing).
pub(crate) fn forward_rows<K: Copy + Default>(reach: i32, off: fn(i32, i32, i32) -> K) -> ([Row<K>; MAX_ROWS], usize) {
    let mut rows = [Row::default(); MAX_ROWS];
    rows[0] = Row {
        dy: 0,
        dz: 0,
        low: off(1, 0, 0),
        high: off(reach, 0, 0),
    };
    let mut len = 1;
    for dz in 0..=reach {
        for dy in -reach..=reach {
            if dz == 0 && dy <= 0 {
                continue;
            }
            rows[len] = Row {
                dy,
                dz,
                low: off(-reach, dy, dz),
                high: off(reach, dy, dz),
            };
            len += 1;
        }
    }
    (rows, len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_keys_order_cells_alike_and_offsets_reach_the_neighbour() {
        let cells = [
            [0, 0, 0],
            [2, 0, 0],
            [0, 1, 0],
            [5, 3, 0],
            [0, 0, 1],
            [SHORT_CELLS - 1, 7, 9],
        ];
        for a in cells {
            for b in cells {
                assert_eq!(
                    pack((a, 1)).cmp(&pack((b, 1))),
                    pack64(a).cmp(&pack64(b)),
                    "{a:?} {b:?}"
                );
            }
            for (dx, dy, dz) in [(-2, 0, 1), (2, -2, 2), (-1, 1, 0), (1, 0, 0)] {
                let n = [a[0] + dx, a[1] + dy, a[2] + dz];
                if n.iter().all(|&c| c >= -2) {
                    assert_eq!(pack64(a).wrapping_add(offset64(dx, dy, dz)), pack64(n));
                    assert_eq!(pack((a, 1)).wrapping_add(offset128(dx, dy, dz)), pack((n, 1)));
                    assert_eq!(unpack64_x(pack64(n)), n[0]);
                }
            }
        }
    }
}
