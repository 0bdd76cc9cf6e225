//! CPU twin of `shaders/cluster_select.wgsl`: from the cluster kernel's
//! labels (every point labelled with its cluster's smallest index, the
//! root) to dense cluster ids for the clusters of [min, max] points, in
//! root order, at most `max_clusters` of them (thesis section 3.6).
//!
//! Argument order = binding order: (params, points, uf, clusters, labels).

use glam::Vec4;

use crate::layout::ClusterSelectParams;

/// What `cluster_select` leaves in `info[0..2]`: clusters within the size
/// limits, and those kept (≤ `max_clusters`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Selected {
    pub total: u32,
    pub kept: u32,
}

/// `count`, `scan`, `assign` and `relabel`: `roots[i]` is point i's root and
/// `sizes[r]` root r's cluster size (the kernel's `uf` halves). `clusters`
/// gets (root, size) per kept cluster, `labels` the dense id of every point
/// (`u32::MAX` for none).
pub fn select(
    params: &ClusterSelectParams,
    roots: &[u32],
    sizes: &[u32],
    clusters: &mut Vec<[u32; 2]>,
    labels: &mut Vec<u32>,
) -> Selected {
    let n = (params.n_points as usize).min(roots.len());
    clusters.clear();
    labels.clear();
    labels.resize(n, u32::MAX);
    let mut total = 0u32;
    for i in 0..n {
        let s = sizes[i];
        if roots[i] == i as u32 && s >= params.min_size && s <= params.max_size {
            if total < params.max_clusters {
                labels[i] = total;
                clusters.push([i as u32, s]);
            }
            total += 1;
        }
    }
    for i in 0..n {
        let r = roots[i] as usize;
        if r != i {
            labels[i] = labels[r];
        }
    }
    Selected {
        total,
        kept: total.min(params.max_clusters),
    }
}

/// `bounds` and `origin`: the lowest corner of the residual points (0 for none).
pub fn origin(points: &[Vec4]) -> [f32; 3] {
    crate::cpu::cluster::min_corner(points)
}

/// `origin`'s hash-table size for `n` points: twice them as a power of two,
/// at least 1024, at most `capacity`.
pub fn table_size(n: u32, capacity: u32) -> u32 {
    (2 * n).max(1024).next_power_of_two().min(capacity)
}

/// `drop_flying`: labels of points the CP filter did not keep become none.
pub fn drop_flying(labels: &mut [u32], keep: &[u32]) {
    for (l, &k) in labels.iter_mut().zip(keep) {
        if k == 0 {
            *l = u32::MAX;
        }
    }
}
