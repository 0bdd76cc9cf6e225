//! The GPU frame's readback header: what the host's recorded copies place
//! at the start of the one staging buffer a frame maps, before the kept
//! clusters (root, size) and the spear models. No kernel writes it whole;
//! this file is its layout, checked against src/layout.rs::FrameReadback.
#import plane_state
#import cluster_info

// A compaction's total: the count, then the indirect-dispatch arguments over
// it (plane_filter's and residual's `total` buffers).
// Keep in sync with src/layout.rs::CompactTotal.
struct CompactTotal {
    count: u32,
    args: array<u32, 3>,
}

// Keep in sync with src/layout.rs::FrameReadback.
struct FrameReadback {
    /// The valid points (plane_filter, mode 0).
    valid: CompactTotal,
    state: PlaneState,
    /// The residual points (the residual kernel).
    residual: CompactTotal,
    info: ClusterInfo,
}
