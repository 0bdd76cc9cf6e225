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

/// The neighbour test shared by every implementation (and the shader).
#[inline]
pub fn close(a: Vec4, b: Vec4, r2: f32) -> bool {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz < r2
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
///
/// Points are sorted by voxel, each voxel's points stored together; every
/// voxel is paired once with itself and its 13 "forward" neighbours (the
/// other 13 see it from their side), and each pair of points closer than κr
/// is united. The kernel walks all 27 neighbours per point instead; the
/// labels are the same (the smallest index of each connected component).
pub fn cluster_voxel(points: &[Vec4], tolerance: f32, origin: [f32; 3]) -> Vec<u32> {
    let n = points.len();
    let inv = 1.0 / tolerance;
    let r2 = tolerance * tolerance;
    let keys: Vec<[i32; 3]> = points.par_iter().map(|p| voxel(*p, origin, inv)).collect();
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.par_sort_unstable_by_key(|&i| keys[i as usize]);
    // Voxels: (key, start, end) into `order`.
    let mut voxels: Vec<([i32; 3], usize, usize)> = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        let key = keys[i as usize];
        match voxels.last_mut() {
            Some(v) if v.0 == key => v.2 = k + 1,
            _ => voxels.push((key, k, k + 1)),
        }
    }
    let index: HashMap<[i32; 3], usize> = voxels.iter().enumerate().map(|(v, x)| (x.0, v)).collect();
    let (xs, ys, zs): (Vec<f32>, Vec<f32>, Vec<f32>) = {
        let p = |f: fn(&Vec4) -> f32| order.iter().map(|&i| f(&points[i as usize])).collect::<Vec<f32>>();
        (p(|v| v.x), p(|v| v.y), p(|v| v.z))
    };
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
    let parent: Vec<AtomicU32> = (0..n as u32).map(AtomicU32::new).collect();
    voxels.par_iter().for_each(|&(key, s0, e0)| {
        let pair = |s1: usize, e1: usize, same: bool| {
            for a in s0..e0 {
                let (ax, ay, az) = (xs[a], ys[a], zs[a]);
                let from = if same { a + 1 } else { s1 };
                for b in from..e1 {
                    let (dx, dy, dz) = (ax - xs[b], ay - ys[b], az - zs[b]);
                    if dx * dx + dy * dy + dz * dz < r2 {
                        union(&parent, order[a], order[b]);
                    }
                }
            }
        };
        pair(s0, e0, true);
        for o in FORWARD {
            if let Some(&v) = index.get(&[key[0] + o[0], key[1] + o[1], key[2] + o[2]]) {
                let (_, s1, e1) = voxels[v];
                pair(s1, e1, false);
            }
        }
    });
    (0..n as u32).map(|i| find(&parent, i)).collect()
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
