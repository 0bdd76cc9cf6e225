//! CPU twins of `shaders/cluster.wgsl`: Euclidean cluster extraction (thesis
//! section 3.6, lines ~4212-4277, PCL's EuclideanClusterExtraction): points
//! closer than κr are in one cluster, transitively; clusters of fewer than
//! `min` or more than `max` points are dropped.
//!
//! Two implementations with the same neighbour test — squared distance
//! dx² + dy² + dz² (f32, in that order) strictly below κr² —:
//! - [`cluster_kdtree`]: the thesis' steps 1-6 with a kd-tree (the oracle);
//! - [`cluster_voxel`]: the CPU backend and the GPU kernel's twin: points
//!   hashed into voxels of edge κr, every pair in neighbouring voxels tested
//!   exactly, union-find with roots at the smallest index (so the labels,
//!   not only the partition, are the same on both backends).

use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering};

use glam::Vec4;
use rayon::prelude::*;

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

/// Voxel of a point: floor((p − origin) / κr) per axis.
#[inline]
pub fn voxel(p: Vec4, origin: [f32; 3], inv_tol: f32) -> [i32; 3] {
    [
        ((p.x - origin[0]) * inv_tol).floor() as i32,
        ((p.y - origin[1]) * inv_tol).floor() as i32,
        ((p.z - origin[2]) * inv_tol).floor() as i32,
    ]
}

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
pub fn cluster_voxel(points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Vec<u32> {
    let mut work = VoxelWork::default();
    work.run(points, tolerance, origin);
    work.labels
}

/// Voxel neighbours paired from one side: every voxel is paired once with
/// itself and with these 13 (the other 13 of its 26 see it from their side).
const FORWARD: [[i32; 3]; 13] = [
    [1, 0, 0],
    [-1, 1, 0],
    [0, 1, 0],
    [1, 1, 0],
    [-1, -1, 1],
    [0, -1, 1],
    [1, -1, 1],
    [-1, 0, 1],
    [0, 0, 1],
    [1, 0, 1],
    [-1, 1, 1],
    [0, 1, 1],
    [1, 1, 1],
];

const EMPTY: u32 = u32::MAX;

/// The buffers of [`cluster_voxel`], reused frame after frame: once they have
/// held the largest cloud, a run allocates nothing.
///
/// Points are bucketed by voxel through an open-addressing hash table
/// (voxels numbered in order of first appearance), counting-sorted so each
/// voxel's points lie together (ascending index), then every voxel is paired
/// with itself and its 13 forward neighbours in parallel and each pair of
/// points closer than κr is united (lock-free union-find, roots at the
/// smallest index). The kernel walks all 27 neighbours per point instead;
/// the labels are the same: the smallest index of each connected component.
#[derive(Default)]
pub struct VoxelWork {
    /// Hash slots: a voxel number or EMPTY.
    table: Vec<u32>,
    /// Per voxel: key, then first point (into `order`), count.
    keys: Vec<[i32; 3]>,
    start: Vec<u32>,
    count: Vec<u32>,
    /// Voxel of each point.
    voxel_of: Vec<u32>,
    /// Points in voxel order, and their coordinates.
    order: Vec<u32>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    ws: Vec<f32>,
    parent: Vec<AtomicU32>,
    /// The result of the last run: the component label of every point.
    pub labels: Vec<u32>,
}

#[inline]
fn slot_of(k: [i32; 3], mask: usize) -> usize {
    let h = (k[0] as u32 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (k[1] as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k[2] as u32 as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    ((h ^ (h >> 29)) as usize) & mask
}

impl VoxelWork {
    /// Buffers for clouds of up to `points` points.
    pub fn with_capacity(points: usize) -> Self {
        let mut w = VoxelWork::default();
        w.reserve(points);
        w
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
        for v in [&mut self.xs, &mut self.ys, &mut self.zs, &mut self.ws] {
            v.reserve(n.saturating_sub(v.len()));
        }
        self.keys.reserve(n.saturating_sub(self.keys.len()));
        if self.parent.len() < n {
            let k = self.parent.len();
            self.parent.extend((k..n).map(|_| AtomicU32::new(0)));
        }
    }

    fn find_voxel(&self, k: [i32; 3], mask: usize) -> Option<u32> {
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

    /// Label the components of `points` into `self.labels`.
    pub fn run(&mut self, points: &[Vec4], tolerance: f32, origin: [f32; 3]) {
        let n = points.len();
        self.reserve(n);
        let inv = 1.0 / tolerance;
        let r2 = tolerance * tolerance;
        let slots = (2 * n).next_power_of_two().max(16);
        let mask = slots - 1;
        self.table[..slots].fill(EMPTY);
        self.keys.clear();
        self.count.clear();
        self.voxel_of.clear();
        // Bucket: number the voxels in order of first appearance.
        for p in points {
            let k = voxel(*p, origin, inv);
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
        }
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
        self.xs.clear();
        self.ys.clear();
        self.zs.clear();
        self.ws.clear();
        for &i in &self.order {
            let p = points[i as usize];
            self.xs.push(p.x);
            self.ys.push(p.y);
            self.zs.push(p.z);
            self.ws.push(p.w);
        }
        for (i, a) in self.parent[..n].iter_mut().enumerate() {
            *a.get_mut() = i as u32;
        }
        let this = &*self;
        let parent = &this.parent[..n];
        (0..this.keys.len()).into_par_iter().with_min_len(64).for_each(|v| {
            let key = this.keys[v];
            let (s0, e0) = (this.start[v] as usize, (this.start[v] + this.count[v]) as usize);
            let pair = |s1: usize, e1: usize, same: bool| {
                for a in s0..e0 {
                    let (ax, ay, az, aw) = (this.xs[a], this.ys[a], this.zs[a], this.ws[a]);
                    let from = if same { a + 1 } else { s1 };
                    for b in from..e1 {
                        let (dx, dy, dz) = (ax - this.xs[b], ay - this.ys[b], az - this.zs[b]);
                        if dx * dx + dy * dy + dz * dz < r2 && aw == this.ws[b] {
                            union(parent, this.order[a], this.order[b]);
                        }
                    }
                }
            };
            pair(s0, e0, true);
            for o in FORWARD {
                if let Some(u) = this.find_voxel(
                    [
                        key[0].wrapping_add(o[0]),
                        key[1].wrapping_add(o[1]),
                        key[2].wrapping_add(o[2]),
                    ],
                    mask,
                ) {
                    let s1 = this.start[u as usize] as usize;
                    pair(s1, s1 + this.count[u as usize] as usize, false);
                }
            }
        });
        let mut labels = std::mem::take(&mut self.labels);
        labels.clear();
        labels.extend((0..n as u32).map(|i| find(&self.parent[..n], i)));
        self.labels = labels;
    }
}

/// Clusters from labels, filtered by size, largest first.
pub fn clusters_from_labels(labels: &[u32], min: usize, max: usize) -> Vec<Vec<u32>> {
    let mut by_root: HashMap<u32, Vec<u32>> = HashMap::new();
    for (i, &l) in labels.iter().enumerate() {
        by_root.entry(l).or_default().push(i as u32);
    }
    sort_clusters(
        by_root
            .into_values()
            .filter(|c| c.len() >= min && c.len() <= max)
            .collect(),
    )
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
