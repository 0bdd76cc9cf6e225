//! CPU twins of `shaders/cluster.wgsl`: Euclidean cluster extraction (thesis
//! section 3.6, lines ~4212-4277, PCL's EuclideanClusterExtraction): points
//! closer than κr are in one cluster, transitively; clusters of fewer than
//! `min` or more than `max` points are dropped.
//!
//! Two implementations with the same neighbour test — squared distance
//! dx² + dy² + dz² (f32, in that order) strictly below κr² —:
//! - [`cluster_kdtree`]: the thesis' steps 1-6 with a kd-tree (the oracle);
//! - [`cluster_voxel`]: the CPU backend and the GPU kernel's twin, whose
//!   cost does not grow with density: voxels a hair under κr/√3 wide, so the
//!   points of one voxel are joined without pair tests, and two neighbouring
//!   voxels are joined by the first close pair found (none when they already
//!   share a root); union-find with roots at the smallest index, so the
//!   labels, not only the partition, are the same on both backends.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use glam::{Vec3A, Vec4};
use rayon::prelude::*;

mod components;
mod kdtree;
mod labels;
mod pairing;
mod union_find;
mod voxel_grid;

use crate::error::{Error, Result};
pub use kdtree::cluster_kdtree;
pub use labels::{clusters_from_labels, sort_clusters};
use union_find::{find, union};
pub use voxel_grid::MAX_CPU_CELLS;
use voxel_grid::{forward_rows, offset128, offset64, pack, pack64, Buckets, EMPTY, SHORT_CELLS};

/// The neighbour test shared by every implementation (and the shader):
/// closer than κr, and the same `w`. A cloud's points all have w = 1 (PCL's
/// semantics exactly); after a detector's mask `w` is the point's box tag
/// ([`crate::cpu::mask_warp::tag`]), so a cluster never spans two boxes.
#[inline]
pub fn close(a: Vec4, b: Vec4, r2: f32) -> bool {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz < r2 && a.w == b.w
}

/// Voxel edge as a fraction of κr: a hair under 1/√3, so any two points in
/// one voxel are closer than κr even after their voxel coordinates are
/// rounded (docs/stages.md, "Clustering"). Points sharing a voxel are joined
/// without pair tests; neighbours lie up to two voxels away per axis.
pub const VOXEL_FRACTION: f32 = 0.576_786_4; // (1/√3)·(1 − 2⁻¹⁰)

/// Points per voxel of κr under which the CPU twin keeps those voxels (13
/// forward neighbours, pair tests inside each) rather than narrow ones (62
/// neighbours, none inside): a scattered cloud's few pair tests cost less
/// than the narrow voxels' neighbours.
pub const SPARSE: f64 = 13.0;

/// [`SPARSE`] in narrow voxels: 13 points a voxel of κr is 2.5 a narrow
/// voxel in a volume (a voxel of κr is 5.2 narrow ones), 4.3 on a surface
/// (3 of them). Between the two a cloud keeps the edge it had.
pub const NARROW_SPARSE: f64 = 2.5;

/// A voxel's span (last point − first + 1) summed over the voxels, in points,
/// under which the CPU twin scans a voxel's points over its span rather than
/// sorting the points by voxel (an organised cloud's voxel spans a few rows).
pub const SPAN: u64 = 64;

/// Whether some point of `a` and some point of `b()` pass `test`, counting
/// the tests made into `tests`; stops at the first such pair.
fn first_close<B: Iterator<Item = Vec4>>(
    a: impl Iterator<Item = Vec4>,
    b: impl Fn() -> B,
    test: &impl Fn(Vec4, Vec4) -> bool,
    tests: &mut u64,
) -> bool {
    for pa in a {
        for pb in b() {
            *tests += 1;
            if test(pa, pb) {
                return true;
            }
        }
    }
    false
}

/// Component label of every point: the smallest index in its cluster.
/// `origin` is the voxel grid's origin (the cloud's minimum corner).
pub fn cluster_voxel(points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Result<Vec<u32>> {
    let mut work = VoxelWork::default();
    work.run(points, tolerance, origin)?;
    Ok(work.labels)
}

/// The buffers of [`cluster_voxel`], reused frame after frame: once they have
/// held the largest cloud, a run allocates nothing.
///
/// Points are bucketed by (voxel, tag) through an open-addressing hash table
/// (voxels numbered in order of first appearance, each with its count, its
/// first point and its points' bounding box). A voxel whose box has a
/// diagonal under κr (every narrow voxel, but for rounding at absurd scales)
/// is *compact*: its points are one component outright, stood for in the
/// union-find by its first point. A voxel of κr (the scattered path) is
/// joined inside first, and is *whole* when its points then form one
/// component (a compact voxel is whole). Voxels are then ranked by
/// (tag, z, y, x) and their points counting-sorted by rank, and every voxel
/// is paired, in parallel, with its forward neighbours, found row by row by
/// cursors that only move forward: boxes farther apart than κr are skipped;
/// two whole voxels already under one root are skipped, else joined on their
/// first close pair; any other pair of voxels is tested exhaustively.
#[derive(Default)]
pub struct VoxelWork {
    /// The voxels of the first half of the points; the second half's,
    /// bucketed in parallel, then taken in (`head` then covers them all).
    head: Buckets,
    tail: Buckets,
    /// Per voxel (`head`'s numbering): compactness.
    compact: Vec<bool>,
    /// Per rank: packed key and voxel number; first point into `order` (one
    /// more entry at the end). Each voxel's rank.
    sorted: Vec<(u128, u32)>,
    /// The same in 64-bit keys, when they fit (a cheaper sort and walk);
    /// one of the two is filled. The voxel of each rank.
    short: Vec<(u64, u32)>,
    by_rank: Vec<u32>,
    start: Vec<u32>,
    rank: Vec<u32>,
    cursor: Vec<u32>,
    /// Points in rank order (ascending index inside a voxel).
    order: Vec<AtomicU32>,
    packed: Vec<Vec4>,
    /// Per rank: the root of its points when they are one component after
    /// the voxel's own pairs (a *whole* voxel), else [`EMPTY`].
    whole: Vec<u32>,
    /// The first point of `tail`'s half (0: not split), and each rank's
    /// cursor into `order` for that half.
    split: usize,
    cursor2: Vec<u32>,
    parent: Vec<AtomicU32>,
    /// Each compact voxel's root at the end.
    roots: Vec<u32>,
    /// Pair tests the last run made (the work bound the tests check).
    pair_tests: AtomicU64,
    /// The voxel edge the last run used, metres, and whether it was κr
    /// (the next run's first guess).
    edge: f64,
    sparse: bool,
    /// Whether the last run scanned voxels over their spans (no sort).
    ranged: bool,
    /// The result of the last run: the component label of every point.
    pub labels: Vec<u32>,
    components: components::Components,
    /// Whether `components` holds the last run's.
    counted: bool,
}

impl VoxelWork {
    /// Buffers for clouds of up to `points` points.
    pub fn with_capacity(points: usize) -> Self {
        let mut w = VoxelWork::default();
        w.reserve(points);
        w
    }

    /// The last run's components: `(root, size)`, each root (a label) once,
    /// in no set order. Counted on the first call after a run (a caller
    /// that wants only the labels, as `cluster::extract_with` does, does
    /// not pay for it).
    pub fn components(&mut self) -> &[(u32, u32)] {
        if !self.counted {
            self.components.find(&self.head, &self.roots, &self.labels);
            self.counted = true;
        }
        &self.components.list
    }

    /// Whether the last run scanned voxels' points over their spans rather
    /// than sorting the points by voxel ([`SPAN`]).
    pub fn scanned_spans(&self) -> bool {
        self.ranged
    }

    /// Pair tests (squared distances) the last run computed.
    pub fn pair_tests(&self) -> u64 {
        self.pair_tests.load(Ordering::Relaxed)
    }

    /// The voxel edge the last run used: κr·[`VOXEL_FRACTION`], or κr for a
    /// scattered cloud ([`SPARSE`]).
    pub fn edge(&self) -> f64 {
        self.edge
    }

    fn reserve(&mut self, n: usize) {
        fn more<T>(v: &mut Vec<T>, n: usize) {
            v.reserve(n.saturating_sub(v.len()));
        }
        for v in [
            &mut self.start,
            &mut self.rank,
            &mut self.cursor,
            &mut self.cursor2,
            &mut self.roots,
            &mut self.labels,
            &mut self.by_rank,
        ] {
            more(v, n + 1);
        }
        more(&mut self.compact, n);
        more(&mut self.sorted, n);
        more(&mut self.short, n);
        more(&mut self.packed, n);
        more(&mut self.whole, n);
        self.components.reserve(n);
        self.head.reserve(n);
        self.tail.reserve(n - n / 2);
        for v in [&mut self.parent, &mut self.order] {
            if v.len() < n {
                let k = v.len();
                v.extend((k..n).map(|_| AtomicU32::new(0)));
            }
        }
    }

    /// Bucket every point into voxels of edge `edge` (`head`), about
    /// `voxels` of them: the two halves in parallel when the cloud is large
    /// enough to gain from it.
    fn bucket(&mut self, points: &[Vec4], origin: [f32; 3], edge: f64, tolerance: f32, voxels: usize) -> Result<()> {
        const SPLIT: usize = 16_384;
        let n = points.len();
        let (head, tail) = (&mut self.head, &mut self.tail);
        if n < SPLIT {
            self.split = 0;
            head.clear(n, voxels);
            return head.bucket(points, 0, origin, edge, tolerance);
        }
        let mid = n / 2;
        self.split = mid;
        head.clear(n, voxels);
        tail.clear(n - mid, voxels / 2);
        let (first, second) = rayon::join(
            || head.bucket(&points[..mid], 0, origin, edge, tolerance),
            || tail.bucket(&points[mid..], mid, origin, edge, tolerance),
        );
        first?;
        second?;
        head.absorb(tail);
        Ok(())
    }

    /// Label the components of `points` into `self.labels`. An error when κr
    /// is not a positive number, a point is not finite, or the cloud spans
    /// more than [`MAX_CPU_CELLS`] voxels along an axis.
    pub fn run(&mut self, points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Result<()> {
        if !(tolerance > 0.0 && tolerance.is_finite()) {
            return Err(Error::Config(format!("cluster tolerance {tolerance} must be positive")));
        }
        let n = points.len();
        self.reserve(n);
        let r2 = tolerance * tolerance;
        // Voxels a hair under κr/√3 (no pair tests inside one) for a dense
        // cloud, voxels of κr for a scattered one; both give the same labels,
        // so the choice is only a guess: the last run's, kept when this
        // cloud's voxels confirm it, else the cloud is bucketed again with
        // the other edge.
        let mut narrow = !self.sparse;
        // The table is sized for twice the last run's voxels (the first
        // try's edge is the last run's), so it seldom grows.
        let last_voxels = 2 * self.head.keys.len();
        for again in [false, true] {
            let (edge, voxels) = if narrow {
                (tolerance as f64 * VOXEL_FRACTION as f64, 0)
            } else {
                (tolerance as f64, n / 4)
            };
            let voxels = if again { voxels } else { voxels.max(last_voxels) };
            self.bucket(points, origin, edge, tolerance, voxels)?;
            self.edge = edge;
            let per_voxel = if narrow { NARROW_SPARSE } else { SPARSE };
            let dense = n as f64 >= per_voxel * self.head.keys.len() as f64;
            if again || dense == narrow {
                break;
            }
            narrow = dense;
        }
        self.sparse = !narrow;
        let edge = self.edge;
        // Neighbours lie up to `reach` voxels away per axis.
        let reach: i32 = if narrow { 2 } else { 1 };
        self.pair_tests.store(0, Ordering::Relaxed);
        let nv = self.head.keys.len();
        // Compact: every pair's f32 test passes when the box's diagonal,
        // exact in f64, is this far under κr² (the test's rounding is ~4 ulp).
        let r2_64 = r2 as f64;
        self.compact.clear();
        self.compact.extend((0..nv).map(|v| {
            let (lo, hi) = (self.head.lo[v], self.head.hi[v]);
            let diag2: f64 = (0..3).map(|k| (hi[k] as f64 - lo[k] as f64).powi(2)).sum();
            self.head.count[v] == 1 || (!f32::from_bits(self.head.keys[v].1).is_nan() && diag2 < r2_64 * (1.0 - 1e-6))
        }));
        // Voxels ranked by (tag, z, y, x): the voxels of one (tag, z, y) row
        // lie together in x order, so each forward neighbour row is found by
        // a cursor that only moves forward (no table lookups).
        // Keys are unique, so sorting by key alone is the order; when every
        // voxel has one tag and small cells, by a 64-bit key of (z, y, x) in
        // the same order (a cheaper sort and walk).
        self.sorted.clear();
        self.short.clear();
        self.by_rank.clear();
        let keys = &self.head.keys;
        let one_tag = keys.iter().all(|k| k.1 == keys[0].1);
        let small = |c: i32| (0..SHORT_CELLS).contains(&c);
        let walk64 = one_tag && keys.iter().all(|k| k.0.iter().all(|&c| small(c)));
        if walk64 {
            self.short
                .extend(keys.iter().enumerate().map(|(v, k)| (pack64(k.0), v as u32)));
            self.short.sort_unstable_by_key(|e| e.0);
            self.by_rank.extend(self.short.iter().map(|e| e.1));
        } else {
            self.sorted
                .extend(keys.iter().enumerate().map(|(v, &k)| (pack(k), v as u32)));
            self.sorted.sort_unstable_by_key(|e| e.0);
            self.by_rank.extend(self.sorted.iter().map(|e| e.1));
        }
        self.rank.clear();
        self.rank.resize(nv, 0);
        self.start.clear();
        let mut acc = 0u32;
        for (r, &v) in self.by_rank.iter().enumerate() {
            self.rank[v as usize] = r as u32;
            self.start.push(acc);
            acc += self.head.count[v as usize];
        }
        self.start.push(acc);
        // A voxel's points lie between its first and last point; when every
        // voxel is compact (a NaN tag's matches nothing) and those spans are
        // short, as an organised cloud's are, the few voxels whose points
        // are scanned below are scanned over their spans, and the points
        // are not sorted by voxel.
        let span: u64 = (0..nv)
            .map(|v| (self.head.last[v] - self.head.first[v]) as u64 + 1)
            .sum();
        let ranged =
            span <= SPAN * n as u64 && (0..nv).all(|v| self.compact[v] || f32::from_bits(self.head.keys[v].1).is_nan());
        self.ranged = ranged;
        // Else a counting sort by rank (stable: ascending index inside a
        // voxel). When the points were bucketed in two halves, the second
        // half's points of a voxel follow the first's, and the halves are
        // sorted in parallel.
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.start[..nv]);
        let split = self.split;
        if split > 0 {
            let before = &self.head.before;
            self.cursor2.clear();
            self.cursor2
                .extend((0..nv).map(|r| self.start[r] + before[self.by_rank[r] as usize]));
        }
        if !ranged {
            let (voxel_of, rank, order) = (&self.head.voxel_of, &self.rank, &self.order[..n]);
            let fill = |from: usize, to: usize, cursor: &mut [u32]| {
                for (i, &v) in voxel_of.iter().enumerate().take(to).skip(from) {
                    let c = &mut cursor[rank[v as usize] as usize];
                    order[*c as usize].store(i as u32, Ordering::Relaxed);
                    *c += 1;
                }
            };
            let (cursor, cursor2) = (&mut self.cursor, &mut self.cursor2);
            if split > 0 {
                rayon::join(|| fill(0, split, cursor), || fill(split, n, cursor2));
            } else {
                fill(0, n, cursor);
            }
        }
        // Voxels of κr are tested pair by pair: their points are copied into
        // rank order, so those tests read them in sequence.
        self.packed.clear();
        if !narrow && !ranged {
            let order = &self.order[..n];
            self.packed.resize(n, Vec4::ZERO);
            self.packed.par_chunks_mut(8192).enumerate().for_each(|(c, chunk)| {
                for (k, p) in chunk.iter_mut().enumerate() {
                    *p = points[order[c * 8192 + k].load(Ordering::Relaxed) as usize];
                }
            });
        }
        // Union-find over points; a compact voxel is its first point.
        let parent = &self.parent[..n];
        parent.par_chunks(8192).enumerate().for_each(|(c, chunk)| {
            for (k, p) in chunk.iter().enumerate() {
                p.store((c * 8192 + k) as u32, Ordering::Relaxed);
            }
        });
        // Points in a row of an organised cloud that are close join their
        // voxels at once (true edges, found in sequence), so that most
        // neighbouring voxels are already one component below and need no
        // search for a close pair. The same two voxels meet again a row of
        // the image later, so each task remembers the pairs it has joined
        // (a small table by voxel pair) and joins each only once.
        let (voxel_of, compact, first) = (&self.head.voxel_of, &self.compact, &self.head.first);
        const ROW_TASK: usize = 8192;
        (0..n.div_ceil(ROW_TASK)).into_par_iter().for_each(|t| {
            let mut joined = [(EMPTY, EMPTY); 1024];
            for i in (t * ROW_TASK).max(1)..((t + 1) * ROW_TASK).min(n) {
                let (v, u) = (voxel_of[i - 1], voxel_of[i]);
                if v == u || !compact[v as usize] || !compact[u as usize] {
                    continue;
                }
                let seen = &mut joined[(v.wrapping_mul(0x9E37_79B9) ^ u) as usize % 1024];
                if *seen != (v, u) && close(points[i - 1], points[i], r2) {
                    union(parent, first[v as usize], first[u as usize]);
                    *seen = (v, u);
                }
            }
        });
        let mut whole_buf = std::mem::take(&mut self.whole);
        let this = &*self;
        let test = |a: Vec4, b: Vec4| {
            let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
            dx * dx + dy * dy + dz * dz < r2
        };
        // The point at a position of `order`, and its index.
        let (order, packed) = (&this.order[..n], &this.packed);
        let id = |a: usize| order[a].load(Ordering::Relaxed);
        let at = |a: usize| {
            if packed.is_empty() {
                points[id(a) as usize]
            } else {
                packed[a]
            }
        };
        // A box gap this far over κr² rules out a pair passing the f32 test.
        let reach2 = r2_64 * (1.0 + 1e-5);
        // κr in voxel edges, squared, with room for the rounding of the gaps.
        let reach_cells2 = reach2 / (edge * edge) * (1.0 + 1e-3);
        // A voxel that is not compact (voxels of κr) is joined inside first,
        // all voxels in parallel (each union stays inside its voxel, so a
        // voxel's outcome is its own): one whose points end as one component
        // is *whole*, and then, like a compact voxel, needs one close pair
        // to join a whole neighbour, and none when they share a root. Each
        // whole voxel's root is kept: two voxels with the same kept root are
        // one component (roots only merge), so most neighbours are passed
        // over without a find.
        (0..nv)
            .into_par_iter()
            .with_min_len(256)
            .map(|r| {
                let v = this.by_rank[r] as usize;
                if this.compact[v] {
                    return find(parent, this.head.first[v]);
                }
                if f32::from_bits(this.head.keys[v].1).is_nan() {
                    return EMPTY;
                }
                let (s0, e0) = (this.start[r] as usize, this.start[r + 1] as usize);
                let mut tests = 0u64;
                for a in s0..e0 {
                    let pa = at(a);
                    for b in a + 1..e0 {
                        tests += 1;
                        if test(pa, at(b)) {
                            union(parent, id(a), id(b));
                        }
                    }
                }
                this.pair_tests.fetch_add(tests, Ordering::Relaxed);
                let root = find(parent, id(s0));
                if (s0 + 1..e0).all(|a| find(parent, id(a)) == root) {
                    root
                } else {
                    EMPTY
                }
            })
            .collect_into_vec(&mut whole_buf);
        let whole = &whole_buf;
        let pairing = pairing::Pairing {
            points,
            order,
            packed,
            start: &this.start,
            head: &this.head,
            compact: &this.compact,
            whole,
            parent,
            ranged,
            origin,
            edge,
            r2,
            reach2,
            reach_cells2,
            pair_tests: &this.pair_tests,
        };
        if walk64 {
            let (rows, len) = forward_rows(reach, offset64);
            pairing.run(&this.short, &rows[..len]);
        } else {
            let (rows, len) = forward_rows(reach, offset128);
            pairing.run(&this.sorted, &rows[..len]);
        }
        // Labels: a compact voxel's root, found once, for all its points.
        let mut roots = std::mem::take(&mut self.roots);
        (0..nv)
            .into_par_iter()
            .with_min_len(512)
            .map(|v| {
                if self.compact[v] {
                    find(parent, self.head.first[v])
                } else {
                    EMPTY
                }
            })
            .collect_into_vec(&mut roots);
        let mut labels = std::mem::take(&mut self.labels);
        let (voxel_of, roots_ref) = (&self.head.voxel_of, &roots);
        (0..n as u32)
            .into_par_iter()
            .with_min_len(4096)
            .map(|i| match roots_ref[voxel_of[i as usize] as usize] {
                EMPTY => find(parent, i),
                root => root,
            })
            .collect_into_vec(&mut labels);
        self.counted = false;
        self.labels = labels;
        self.roots = roots;
        self.whole = whole_buf;
        Ok(())
    }
}

/// Minimum corner of the points (the voxel origin), `[0; 3]` for none. A
/// NaN coordinate is passed over (as `f32::min` does); SIMD lanes, chunks
/// in parallel.
pub fn min_corner(points: &[Vec4]) -> [f32; 3] {
    if points.is_empty() {
        return [0.0; 3];
    }
    points
        .par_chunks(16_384)
        .map(|c| {
            c.iter()
                .fold(Vec3A::INFINITY, |m, p| corner_min(m, Vec3A::from_vec4(*p)))
        })
        .reduce(|| Vec3A::INFINITY, corner_min)
        .to_array()
}

/// [`min_corner`]'s step: the lane-wise minimum of `m` and `q`, keeping
/// `m`'s lane where `q`'s is NaN.
#[inline]
pub fn corner_min(m: Vec3A, q: Vec3A) -> Vec3A {
    Vec3A::select(q.cmplt(m), q, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, step: f32) -> Vec<Vec4> {
        (0..n)
            .map(|i| Vec4::new(step * (i % 300) as f32, step * (i / 300) as f32, 1.0, 1.0))
            .collect()
    }

    /// The work stays linear in the points however dense the cloud or wide
    /// κr: under 16 pair tests per point (0.3 on the 1 mm grid, 7 on the
    /// 0.2 mm one, whose 2 cm voxels hold 400 and 10,000 points).
    #[test]
    fn min_corner_passes_over_nan_and_takes_each_axis_minimum() {
        let mut pts: Vec<Vec4> = (0..40_000)
            .map(|i| {
                Vec4::new(
                    1.0 + (i % 7) as f32,
                    2.0 - (i % 5) as f32 * 0.5,
                    3.0 + (i / 9000) as f32,
                    1.0,
                )
            })
            .collect();
        pts[39_999].y = -4.0;
        pts[20_000].z = f32::NAN;
        pts[0].x = f32::NAN;
        assert_eq!(min_corner(&pts), [1.0, -4.0, 3.0]);
        assert_eq!(min_corner(&[]), [0.0; 3]);
    }

    #[test]
    fn pair_tests_do_not_grow_with_density() {
        let mut w = VoxelWork::default();
        for (pts, tol) in [
            (grid(90_000, 0.001), 0.02f32), // a dense surface
            (grid(90_000, 0.0002), 0.02),   // five times denser
            (grid(90_000, 0.001), 20.0),    // everything in one voxel
            (grid(90_000, 0.001), 0.00101), // about a point per voxel
        ] {
            w.run(&pts, tol, min_corner(&pts)).unwrap();
            let per_point = w.pair_tests() as f64 / pts.len() as f64;
            assert!(per_point < 16.0, "κr {tol}: {per_point} pair tests per point");
            let roots = w.labels.iter().enumerate().filter(|&(i, &l)| i as u32 == l).count();
            assert_eq!(roots, 1, "κr {tol}: one connected grid");
            // Dense: narrow voxels; about a point per voxel of κr: those.
            let narrow = tol as f64 * VOXEL_FRACTION as f64;
            let want = if tol < 0.002 { tol as f64 } else { narrow };
            assert_eq!(w.edge(), want, "κr {tol}");
        }
    }

    /// `components()` is the labels' (root, count), each root once, for a
    /// dense cloud (compact voxels) and a scattered one (voxels of κr, loose
    /// points), and is counted anew after each run.
    #[test]
    fn components_are_the_labels_roots_and_counts_after_every_run() {
        let mut w = VoxelWork::default();
        let u = |i: u64| crate::rng::uniform(7, i) as f32;
        let scattered: Vec<Vec4> = (0..4000u64)
            .map(|i| Vec4::new(u(3 * i), u(3 * i + 1) * 0.5, 1.0 + u(3 * i + 2) * 0.1, 1.0))
            .collect();
        // A dense grid cut into four patches by a gap of columns and one of rows.
        let patches: Vec<Vec4> = grid(9000, 0.001)
            .into_iter()
            .enumerate()
            .filter(|&(i, _)| !(100..110).contains(&(i % 300)) && !(10..14).contains(&(i / 300)))
            .map(|(_, p)| p)
            .collect();
        for (pts, tol) in [
            (patches.clone(), 0.0025f32),
            (scattered.clone(), 0.02),
            (patches, 0.0009),
            (scattered, 0.015),
        ] {
            w.run(&pts, tol, min_corner(&pts)).unwrap();
            let mut want: std::collections::HashMap<u32, u32> = Default::default();
            for &l in &w.labels {
                *want.entry(l).or_default() += 1;
            }
            let mut want: Vec<(u32, u32)> = want.into_iter().collect();
            want.sort_unstable();
            assert!(want.len() > 1, "κr {tol}: more than one component");
            let mut got = w.components().to_vec();
            got.sort_unstable();
            assert_eq!(got, want, "κr {tol}");
        }
    }

    /// A compact voxel is one component only when its points are close: a
    /// grid spaced just over κr stays apart, one just under joins.
    #[test]
    fn spacing_just_over_tolerance_stays_apart() {
        let mut w = VoxelWork::default();
        for (step, want) in [(0.020_01f32, 900), (0.019_99, 1)] {
            let pts = grid(900, step);
            w.run(&pts, 0.02, min_corner(&pts)).unwrap();
            let roots = w.labels.iter().enumerate().filter(|&(i, &l)| i as u32 == l).count();
            assert_eq!(roots, want, "step {step}");
            assert_eq!(
                clusters_from_labels(&w.labels, 1, usize::MAX),
                cluster_kdtree(&pts, 0.02, 1, usize::MAX)
            );
        }
    }

    /// Rows 0.9 κr apart (points 0.2 κr apart along them, narrow voxels)
    /// are joined only by a close pair found between their voxels: found
    /// over the voxels' spans in raster order, and through the sort by
    /// voxel when the same points are shuffled.
    #[test]
    fn rows_joined_by_a_scan_over_spans_or_through_the_sort() {
        let tol = 0.02f32;
        let raster: Vec<Vec4> = (0..3000)
            .map(|i| Vec4::new(0.2 * tol * (i % 300) as f32, 0.9 * tol * (i / 300) as f32, 1.0, 1.0))
            .collect();
        let mut shuffled = raster.clone();
        for i in (1..shuffled.len()).rev() {
            shuffled.swap(i, (crate::rng::hash64(7, i as u64) % (i as u64 + 1)) as usize);
        }
        let mut w = VoxelWork::default();
        for (pts, spans) in [(&raster, true), (&shuffled, false)] {
            w.run(pts, tol, min_corner(pts)).unwrap();
            assert_eq!(w.scanned_spans(), spans);
            assert_eq!(w.edge(), tol as f64 * VOXEL_FRACTION as f64);
            assert!(w.pair_tests() > 0);
            let got = clusters_from_labels(&w.labels, 1, usize::MAX);
            assert_eq!(got.len(), 1, "one sheet (spans {spans})");
            assert_eq!(got, cluster_kdtree(pts, tol, 1, usize::MAX));
        }
    }

    /// Three narrow voxels in a plane: A (cell 0, 0) and C (cell 1, 1),
    /// joined by the row joins (consecutive and close), and B (cell 1, 0),
    /// A's row neighbour but farther than κr from it, close to C only. A
    /// run of one root must stop at B, whose root differs: were B walked as
    /// part of A's run, C's row (all of A's root) would be passed over for
    /// B too, and B would stay apart.
    #[test]
    fn a_run_of_one_root_stops_at_a_voxel_of_another() {
        let tol = 1.0f32;
        let at = |x: f32, y: f32, k: usize| Vec4::new(x + 1e-3 * k as f32, y, 0.05, 1.0);
        let mut pts: Vec<Vec4> = (0..10).map(|k| at(1.1, 0.3, k)).collect(); // B
        pts.extend((0..10).map(|k| at(0.05, 0.05, k))); // A
        pts.extend((0..10).map(|k| at(0.6, 0.6, k))); // C
        let mut w = VoxelWork::default();
        w.run(&pts, tol, [0.0; 3]).unwrap();
        assert_eq!(w.edge(), tol as f64 * VOXEL_FRACTION as f64);
        let got = clusters_from_labels(&w.labels, 1, usize::MAX);
        assert_eq!(got, cluster_kdtree(&pts, tol, 1, usize::MAX));
        assert_eq!(got.len(), 1, "B joins C, C joins A");
    }

    /// A scattered cloud after a larger one: its voxels of κr are all single
    /// points (compact), so it is scanned over spans, and nothing reads the
    /// larger cloud's sort (stale indices beyond this cloud).
    #[test]
    fn a_scattered_cloud_after_a_sorted_one_reads_nothing_stale() {
        let tol = 0.02f32;
        let mut big: Vec<Vec4> = (0..3000)
            .map(|i| Vec4::new(0.2 * tol * (i % 300) as f32, 0.9 * tol * (i / 300) as f32, 1.0, 1.0))
            .collect();
        for i in (1..big.len()).rev() {
            big.swap(i, (crate::rng::hash64(3, i as u64) % (i as u64 + 1)) as usize);
        }
        let scattered = grid(100, 3.0 * tol);
        let mut w = VoxelWork::default();
        w.run(&big, tol, min_corner(&big)).unwrap();
        assert!(!w.scanned_spans());
        w.run(&scattered, tol, min_corner(&scattered)).unwrap();
        assert!(w.scanned_spans());
        assert_eq!(w.edge(), tol as f64);
        assert_eq!(
            clusters_from_labels(&w.labels, 1, usize::MAX),
            cluster_kdtree(&scattered, tol, 1, usize::MAX)
        );
    }

    /// Root labels and arbitrary labels give the same clusters.
    #[test]
    fn clusters_from_labels_groups_filters_and_orders() {
        let roots = [0u32, 1, 0, 3, 1, 0, 3, 7];
        let want = vec![vec![0, 2, 5], vec![1, 4], vec![3, 6]];
        assert_eq!(clusters_from_labels(&roots, 2, 3), want);
        assert_eq!(clusters_from_labels(&roots, 3, 3), vec![vec![0, 2, 5]]);
        let other: Vec<u32> = roots.iter().map(|&l| l + 100).collect();
        assert_eq!(clusters_from_labels(&other, 2, 3), want);
        assert_eq!(
            clusters_from_labels(&roots, 1, 2),
            vec![vec![1, 4], vec![3, 6], vec![7]]
        );
    }

    #[test]
    fn a_grid_wider_than_the_cpu_holds_is_an_error_naming_the_limit() {
        let pts = grid(10, 0.01);
        let e = cluster_voxel(&pts, 1e-30, min_corner(&pts)).unwrap_err().to_string();
        assert!(
            e.contains("1073741824 voxels a side") && e.contains("raise the tolerance"),
            "{e}"
        );
        for t in [0.0, -0.02, f32::NAN, f32::INFINITY] {
            assert!(cluster_voxel(&pts, t, min_corner(&pts)).is_err(), "κr {t}");
        }
        let mut bad = pts.clone();
        bad[3].x = f32::INFINITY;
        let e = cluster_voxel(&bad, 0.02, [0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("point 3 is not finite"), "{e}");
    }
}
