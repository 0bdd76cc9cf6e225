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

use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use glam::Vec4;
use rayon::prelude::*;

use crate::error::{Error, Result};

/// The neighbour test shared by every implementation (and the shader):
/// closer than κr, and the same `w`. A cloud's points all have w = 1 (PCL's
/// semantics exactly); after a detector's mask `w` is the point's box tag
/// ([`crate::cpu::mask_warp::tag`]), so a cluster never spans two boxes.
#[inline]
pub fn close(a: Vec4, b: Vec4, r2: f32) -> bool {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz < r2 && a.w == b.w
}

/// Clusters as sorted index lists, largest first (ties: smallest first index).
pub fn sort_clusters(mut c: Vec<Vec<u32>>) -> Vec<Vec<u32>> {
    for v in &mut c {
        v.sort_unstable();
    }
    c.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    c
}

/// The thesis' algorithm (section 3.6, steps 1-6) on a kd-tree:
///
/// 1. build a kd-tree of the points;
/// 2. start with an empty list of clusters and a queue;
/// 3. for every point not yet processed, add it to the queue;
/// 4. for every point in the queue, find its neighbours closer than κr and
///    add the unprocessed ones to the queue;
/// 5. when the queue is empty, it is a cluster;
/// 6. repeat until every point is processed.
pub fn cluster_kdtree(points: &[Vec4], tolerance: f32, min: usize, max: usize) -> Vec<Vec<u32>> {
    use kiddo::float::kdtree::KdTree;
    use kiddo::SquaredEuclidean;
    let r2 = tolerance * tolerance;
    let mut tree: KdTree<f32, u64, 3, 256, u32> = KdTree::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        tree.add(&[p.x, p.y, p.z], i as u64);
    }
    let mut processed = vec![false; points.len()];
    let mut clusters = Vec::new();
    for s in 0..points.len() {
        if processed[s] {
            continue;
        }
        processed[s] = true;
        let mut queue = vec![s as u32];
        let mut k = 0;
        while k < queue.len() {
            let q = points[queue[k] as usize];
            // Query a hair wide, then apply the exact shared test.
            for nb in tree.within_unsorted::<SquaredEuclidean>(&[q.x, q.y, q.z], r2 * 1.0001 + 1e-12) {
                let j = nb.item as usize;
                if !processed[j] && close(q, points[j], r2) {
                    processed[j] = true;
                    queue.push(j as u32);
                }
            }
            k += 1;
        }
        if queue.len() >= min && queue.len() <= max {
            clusters.push(queue);
        }
    }
    sort_clusters(clusters)
}

/// Voxel edge as a fraction of κr: a hair under 1/√3, so any two points in
/// one voxel are closer than κr even after their voxel coordinates are
/// rounded (docs/stages.md, "Clustering"). Points sharing a voxel are joined
/// without pair tests; neighbours lie up to two voxels away per axis.
pub const VOXEL_FRACTION: f32 = 0.576_786_4; // (1/√3)·(1 − 2⁻¹⁰)

/// Points per voxel of κr under which the CPU twin keeps those voxels (13
/// forward neighbours, pair tests inside each) rather than narrow ones (62
/// neighbours, none inside): a scattered cloud's few pair tests cost less
/// than the narrow voxels' lookups. 13 of κr is 2.5 narrow voxels' worth.
pub const SPARSE: f64 = 13.0;

/// Voxel coordinates the CPU twin holds per axis (the cloud's extent over
/// the voxel edge); a wider cloud, or a smaller κr, is an error naming both.
pub const MAX_CPU_CELLS: f64 = (1u64 << 30) as f64;

/// Voxel offsets −2..=2 per axis, numbered k = (dx+2) + 5(dy+2) + 25(dz+2):
/// 62 is the voxel itself, 63..125 the forward half (the shader's numbering).
#[inline]
pub fn offset(k: u32) -> [i32; 3] {
    [(k % 5) as i32 - 2, ((k / 5) % 5) as i32 - 2, (k / 25) as i32 - 2]
}

/// The first forward offset (k = 63) and one past the last.
pub const FORWARD: std::ops::Range<u32> = 63..125;

/// The 62 forward offsets as a list.
const ALL_FORWARD: [u32; 62] = {
    let mut out = [0u32; 62];
    let mut k = 63u32;
    while k < 125 {
        out[(k - 63) as usize] = k;
        k += 1;
    }
    out
};

/// The 13 forward offsets within one voxel per axis (voxels of κr).
const NEAR_FORWARD: [u32; 13] = {
    let mut out = [0u32; 13];
    let (mut k, mut n) = (63u32, 0);
    while k < 125 {
        let (x, y, z) = (k % 5, (k / 5) % 5, k / 25);
        if x >= 1 && x <= 3 && y >= 1 && y <= 3 && z >= 1 && z <= 3 {
            out[n] = k;
            n += 1;
        }
        k += 1;
    }
    out
};

/// Root of `x`, halving the path on the way (any ancestor is a valid parent,
/// so the racy store is safe; roots only move by `union`'s CAS).
fn find(parent: &[AtomicU32], mut x: u32) -> u32 {
    loop {
        let p = parent[x as usize].load(Ordering::Relaxed);
        if p == x {
            return x;
        }
        let g = parent[p as usize].load(Ordering::Relaxed);
        if g != p {
            let _ = parent[x as usize].compare_exchange(p, g, Ordering::Relaxed, Ordering::Relaxed);
        }
        x = g;
    }
}

/// Lock-free union by smallest root (the shader's `union`).
fn union(parent: &[AtomicU32], a: u32, b: u32) {
    let (mut ra, mut rb) = (find(parent, a), find(parent, b));
    while ra != rb {
        let (hi, lo) = (ra.max(rb), ra.min(rb));
        match parent[hi as usize].compare_exchange_weak(hi, lo, Ordering::AcqRel, Ordering::Relaxed) {
            Ok(_) => return,
            Err(_) => {
                ra = find(parent, hi);
                rb = find(parent, lo);
            }
        }
    }
}

/// Component label of every point: the smallest index in its cluster.
/// `origin` is the voxel grid's origin (the cloud's minimum corner).
pub fn cluster_voxel(points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Result<Vec<u32>> {
    let mut work = VoxelWork::default();
    work.run(points, tolerance, origin)?;
    Ok(work.labels)
}

const EMPTY: u32 = u32::MAX;

/// A voxel's key: its cell and the w (box tag) bits of its points, so a
/// voxel never mixes tags and [`close`]'s `w` test holds inside it.
type Key = ([i32; 3], u32);

/// The buffers of [`cluster_voxel`], reused frame after frame: once they have
/// held the largest cloud, a run allocates nothing.
///
/// Points are bucketed by (voxel, tag) through an open-addressing hash table
/// (voxels numbered in order of first appearance) and counting-sorted so
/// each voxel's points lie together in ascending index. A voxel whose
/// points' bounding box has a diagonal under κr (every voxel, but for
/// rounding at absurd scales) is *compact*: its points are one component
/// outright. Then every voxel is paired, in parallel, with its forward
/// neighbours: boxes farther apart than κr are skipped; two compact voxels
/// already under one root are skipped; otherwise points are tested until
/// the first close pair (compact) or exhaustively (not compact).
#[derive(Default)]
pub struct VoxelWork {
    /// Hash slots: a voxel number or EMPTY.
    table: Vec<u32>,
    /// Per voxel: key, first point (into `order`), count, bounds, compact.
    keys: Vec<Key>,
    start: Vec<u32>,
    count: Vec<u32>,
    lo: Vec<[f32; 3]>,
    hi: Vec<[f32; 3]>,
    compact: Vec<bool>,
    /// Voxel of each point.
    voxel_of: Vec<u32>,
    /// Points in voxel order, and their coordinates.
    order: Vec<u32>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    parent: Vec<AtomicU32>,
    /// Pair tests the last run made (the work bound the tests check).
    pair_tests: AtomicU64,
    /// The voxel edge the last run used, metres.
    edge: f64,
    /// The result of the last run: the component label of every point.
    pub labels: Vec<u32>,
}

#[inline]
fn slot_of(k: Key, mask: usize) -> usize {
    let h = (k.0[0] as u32 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (k.0[1] as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k.0[2] as u32 as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ (k.1 as u64).wrapping_mul(0x27D4_EB2F_1656_67C5);
    ((h ^ (h >> 29)) as usize) & mask
}

/// Squared distance between two boxes (0 when they overlap), in f64.
#[inline]
fn box_gap2(alo: [f32; 3], ahi: [f32; 3], blo: [f32; 3], bhi: [f32; 3]) -> f64 {
    (0..3)
        .map(|k| {
            let g = (blo[k] as f64 - ahi[k] as f64)
                .max(alo[k] as f64 - bhi[k] as f64)
                .max(0.0);
            g * g
        })
        .sum()
}

impl VoxelWork {
    /// Buffers for clouds of up to `points` points.
    pub fn with_capacity(points: usize) -> Self {
        let mut w = VoxelWork::default();
        w.reserve(points);
        w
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
        let slots = (2 * n).next_power_of_two().max(16);
        if self.table.len() < slots {
            self.table.resize(slots, EMPTY);
        }
        for v in [
            &mut self.start,
            &mut self.count,
            &mut self.voxel_of,
            &mut self.order,
            &mut self.labels,
        ] {
            v.reserve(n.saturating_sub(v.len()));
        }
        for v in [&mut self.xs, &mut self.ys, &mut self.zs] {
            v.reserve(n.saturating_sub(v.len()));
        }
        for v in [&mut self.lo, &mut self.hi] {
            v.reserve(n.saturating_sub(v.len()));
        }
        self.keys.reserve(n.saturating_sub(self.keys.len()));
        self.compact.reserve(n.saturating_sub(self.compact.len()));
        if self.parent.len() < n {
            let k = self.parent.len();
            self.parent.extend((k..n).map(|_| AtomicU32::new(0)));
        }
    }

    fn find_voxel(&self, k: Key, mask: usize) -> Option<u32> {
        let mut s = slot_of(k, mask);
        loop {
            let v = self.table[s];
            if v == EMPTY {
                return None;
            }
            if self.keys[v as usize] == k {
                return Some(v);
            }
            s = (s + 1) & mask;
        }
    }

    /// Number the voxels of edge `edge` in order of first appearance: each
    /// point's voxel, each voxel's key and count; the table's mask. Every
    /// `stride`-th point only (from the first) when probing the density.
    fn bucket(&mut self, points: &[Vec4], origin: [f32; 3], edge: f64, tolerance: f32, stride: usize) -> Result<usize> {
        let n = points.len();
        let inv = 1.0 / edge;
        // The table starts small and doubles while voxels fill half of it,
        // so it stays in cache (a dense cloud has ~20 points a voxel).
        let most = (2 * n).next_power_of_two().max(16);
        let mut mask = most.min(4096) - 1;
        self.table[..=mask].fill(EMPTY);
        self.keys.clear();
        self.count.clear();
        self.voxel_of.clear();
        // Bucket: number the voxels in order of first appearance. An
        // organised cloud's neighbours in order mostly share a voxel, so the
        // last voxel is tried before the table.
        let mut last: Option<(Key, u32)> = None;
        for (i, p) in points.iter().enumerate().step_by(stride.max(1)) {
            let mut cell = [0i32; 3];
            for (a, (c, o)) in [p.x, p.y, p.z].into_iter().zip(origin).enumerate() {
                // floor(t) lies in [0, MAX) exactly when t does, and there
                // truncation is the floor (no call to libm's floor per axis).
                let t = (c as f64 - o as f64) * inv;
                if !(0.0..MAX_CPU_CELLS).contains(&t) {
                    return Err(if c.is_finite() {
                        Error::Frame(format!(
                            "cluster: point {i} lies {t:.1e} voxels from the grid's origin along {}; the CPU grid \
                             holds {MAX_CPU_CELLS:.0} voxels a side, each {edge:.1e} m \
                             (κr = {tolerance:e} m): raise the tolerance",
                            ["x", "y", "z"][a]
                        ))
                    } else {
                        Error::Frame(format!("cluster: point {i} is not finite ({c})"))
                    });
                }
                cell[a] = t as i32;
            }
            let k = (cell, p.w.to_bits());
            if let Some((lk, lv)) = last {
                if lk == k {
                    self.count[lv as usize] += 1;
                    self.voxel_of.push(lv);
                    continue;
                }
            }
            if 2 * (self.keys.len() + 1) > mask + 1 && mask + 1 < most {
                mask = 2 * mask + 1;
                self.table[..=mask].fill(EMPTY);
                for (v, &key) in self.keys.iter().enumerate() {
                    let mut s = slot_of(key, mask);
                    while self.table[s] != EMPTY {
                        s = (s + 1) & mask;
                    }
                    self.table[s] = v as u32;
                }
            }
            let mut s = slot_of(k, mask);
            let v = loop {
                let v = self.table[s];
                if v == EMPTY {
                    let v = self.keys.len() as u32;
                    self.table[s] = v;
                    self.keys.push(k);
                    self.count.push(0);
                    break v;
                }
                if self.keys[v as usize] == k {
                    break v;
                }
                s = (s + 1) & mask;
            };
            self.count[v as usize] += 1;
            self.voxel_of.push(v);
            last = Some((k, v));
        }
        Ok(mask)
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
        // Voxels of κr where they would hold fewer than SPARSE points on
        // average, else voxels a hair under κr/√3 (no pair tests inside
        // one); both give the same labels. The density is probed on every
        // PROBE-th point: a dense cloud's sample still finds (nearly) every
        // voxel of κr, a scattered one's finds a voxel per sampled point.
        const PROBE: usize = 8;
        self.bucket(points, origin, tolerance as f64, tolerance, PROBE)?;
        let narrow = n as f64 >= SPARSE * self.keys.len() as f64;
        let edge = if narrow {
            tolerance as f64 * VOXEL_FRACTION as f64
        } else {
            tolerance as f64
        };
        let mask = self.bucket(points, origin, edge, tolerance, 1)?;
        let offsets: &[u32] = if narrow { &ALL_FORWARD } else { &NEAR_FORWARD };
        self.edge = edge;
        self.pair_tests.store(0, Ordering::Relaxed);
        // Counting sort by voxel (stable: ascending index inside a voxel).
        self.start.clear();
        let mut acc = 0u32;
        for &c in &self.count {
            self.start.push(acc);
            acc += c;
        }
        self.order.clear();
        self.order.resize(n, 0);
        for (i, &v) in self.voxel_of.iter().enumerate() {
            let s = &mut self.start[v as usize];
            self.order[*s as usize] = i as u32;
            *s += 1;
        }
        // `start` now holds each voxel's end; turn it back into its start.
        for (s, &c) in self.start.iter_mut().zip(&self.count) {
            *s -= c;
        }
        // Coordinates in voxel order, each voxel's bounds, compactness, and
        // the compact voxels' unions (every member under the first, the
        // voxel's smallest index), in one pass over the voxels.
        self.xs.clear();
        self.ys.clear();
        self.zs.clear();
        self.lo.clear();
        self.hi.clear();
        self.compact.clear();
        let r2_64 = r2 as f64;
        for v in 0..self.keys.len() {
            let (s0, e0) = (self.start[v] as usize, (self.start[v] + self.count[v]) as usize);
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for &i in &self.order[s0..e0] {
                let p = points[i as usize];
                self.xs.push(p.x);
                self.ys.push(p.y);
                self.zs.push(p.z);
                for (k, c) in [p.x, p.y, p.z].into_iter().enumerate() {
                    lo[k] = lo[k].min(c);
                    hi[k] = hi[k].max(c);
                }
            }
            // Every pair's f32 test passes when the box's diagonal, exact in
            // f64, is this far under κr² (the test's rounding is ~4 ulp).
            let diag2: f64 = (0..3).map(|k| (hi[k] as f64 - lo[k] as f64).powi(2)).sum();
            let compact = e0 - s0 == 1 || (!f32::from_bits(self.keys[v].1).is_nan() && diag2 < r2_64 * (1.0 - 1e-6));
            self.lo.push(lo);
            self.hi.push(hi);
            self.compact.push(compact);
            let first = self.order[s0];
            for a in s0..e0 {
                let i = self.order[a];
                *self.parent[i as usize].get_mut() = if compact { first } else { i };
            }
        }
        let this = &*self;
        let parent = &this.parent[..n];
        let test = |a: usize, b: usize| {
            let (dx, dy, dz) = (
                this.xs[a] - this.xs[b],
                this.ys[a] - this.ys[b],
                this.zs[a] - this.zs[b],
            );
            dx * dx + dy * dy + dz * dz < r2
        };
        // A box gap this far over κr² rules out a pair passing the f32 test.
        let reach2 = r2_64 * (1.0 + 1e-5);
        // κr in voxel edges, squared, with room for the rounding of the gaps.
        let reach_cells2 = reach2 / (edge * edge) * (1.0 + 1e-3);
        (0..this.keys.len()).into_par_iter().with_min_len(64).for_each(|v| {
            let (cell, w) = this.keys[v];
            let (s0, e0) = (this.start[v] as usize, (this.start[v] + this.count[v]) as usize);
            if f32::from_bits(w).is_nan() {
                return; // a NaN tag matches nothing (close's w test)
            }
            // The gap, in voxel edges, from this voxel's points to the cell
            // `d` voxels away along each axis (d = −2..=2): a cell whose gaps
            // add up to more than κr holds no neighbour, and is skipped
            // before the table (cheap where most neighbour cells are empty).
            let gaps = [0, 1, 2].map(|a| {
                let base = origin[a] as f64 + cell[a] as f64 * edge;
                let l = (this.lo[v][a] as f64 - base) / edge;
                let h = (this.hi[v][a] as f64 - base) / edge;
                [1.0 + l, l, 0.0, 1.0 - h, 2.0 - h].map(|g: f64| g.max(0.0).powi(2))
            });
            let mut tests = 0u64;
            if !this.compact[v] {
                for a in s0..e0 {
                    for b in a + 1..e0 {
                        tests += 1;
                        if test(a, b) {
                            union(parent, this.order[a], this.order[b]);
                        }
                    }
                }
            }
            for &k in offsets {
                let o = offset(k);
                let gap2 = gaps[0][(o[0] + 2) as usize] + gaps[1][(o[1] + 2) as usize] + gaps[2][(o[2] + 2) as usize];
                if gap2 > reach_cells2 {
                    continue;
                }
                let nc = [cell[0] + o[0], cell[1] + o[1], cell[2] + o[2]];
                let Some(u) = this.find_voxel((nc, w), mask) else {
                    continue;
                };
                let u = u as usize;
                if box_gap2(this.lo[v], this.hi[v], this.lo[u], this.hi[u]) > reach2 {
                    continue;
                }
                let (s1, e1) = (this.start[u] as usize, (this.start[u] + this.count[u]) as usize);
                if this.compact[v] && this.compact[u] {
                    // One close pair joins the two components.
                    if find(parent, this.order[s0]) == find(parent, this.order[s1]) {
                        continue;
                    }
                    'scan: for a in s0..e0 {
                        let pa = [this.xs[a], this.ys[a], this.zs[a]];
                        if box_gap2(pa, pa, this.lo[u], this.hi[u]) > reach2 {
                            continue;
                        }
                        for b in s1..e1 {
                            tests += 1;
                            if test(a, b) {
                                union(parent, this.order[a], this.order[b]);
                                break 'scan;
                            }
                        }
                    }
                } else {
                    for a in s0..e0 {
                        for b in s1..e1 {
                            tests += 1;
                            if test(a, b) {
                                union(parent, this.order[a], this.order[b]);
                            }
                        }
                    }
                }
            }
            this.pair_tests.fetch_add(tests, Ordering::Relaxed);
        });
        let mut labels = std::mem::take(&mut self.labels);
        labels.clear();
        labels.extend((0..n as u32).map(|i| find(&self.parent[..n], i)));
        self.labels = labels;
        Ok(())
    }
}

/// Clusters from labels, filtered by size, largest first. Labels are point
/// indices (each cluster's root) in an array as long as the points; any
/// other label is grouped through a map.
pub fn clusters_from_labels(labels: &[u32], min: usize, max: usize) -> Vec<Vec<u32>> {
    let n = labels.len();
    if labels.iter().any(|&l| l as usize >= n) {
        let mut by_root: HashMap<u32, Vec<u32>> = HashMap::new();
        for (i, &l) in labels.iter().enumerate() {
            by_root.entry(l).or_default().push(i as u32);
        }
        let keep = by_root.into_values().filter(|c| c.len() >= min && c.len() <= max);
        return sort_clusters(keep.collect());
    }
    let mut size = vec![0u32; n];
    for &l in labels {
        size[l as usize] += 1;
    }
    let mut slot = vec![u32::MAX; n];
    let mut clusters: Vec<Vec<u32>> = Vec::new();
    for (i, &l) in labels.iter().enumerate() {
        let l = l as usize;
        if slot[l] == u32::MAX && (min..=max).contains(&(size[l] as usize)) {
            slot[l] = clusters.len() as u32;
            clusters.push(Vec::with_capacity(size[l] as usize));
        }
        if slot[l] != u32::MAX {
            clusters[slot[l] as usize].push(i as u32);
        }
    }
    sort_clusters(clusters)
}

/// Minimum corner of the points (the voxel origin), `[0; 3]` for none.
pub fn min_corner(points: &[Vec4]) -> [f32; 3] {
    if points.is_empty() {
        return [0.0; 3];
    }
    points
        .iter()
        .fold([f32::INFINITY; 3], |m, p| [m[0].min(p.x), m[1].min(p.y), m[2].min(p.z)])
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
