//! `ClusterInfo`, the GPU frame's cluster counters: written by
//! cluster_select, read back in the frame's header (readback.wgsl).

// The frame's cluster counters; the host reads them back and dispatches
// `cluster`'s link and `spear_model` from the two argument triples.
// Keep in sync with src/layout.rs::ClusterInfo.
struct ClusterInfo {
    /// Clusters within the size limits, and those kept (<= max_clusters).
    clusters: atomic<u32>,
    kept: atomic<u32>,
    /// Indirect-dispatch arguments of cluster's `link` and of spear_model.
    link_args: array<atomic<u32>, 3>,
    model_args: array<atomic<u32>, 3>,
    /// The residual points' lowest corner, order-preserving encoded.
    lowest: array<atomic<u32>, 3>,
    _pad0: atomic<u32>,
    /// The voxel grid's origin (f32 bits) and this frame's hash-table slots.
    origin: array<atomic<u32>, 3>,
    table_slots: atomic<u32>,
    /// cluster's stats: the largest voxel, keys outside the grid.
    largest_voxel: atomic<u32>,
    out_of_grid: atomic<u32>,
    _pad1: atomic<u32>,
    _pad2: atomic<u32>,
}
