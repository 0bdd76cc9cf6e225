//! `PlaneState`, the soil plane as plane_solve leaves it on the GPU; the
//! frame's readback header carries it (readback.wgsl).

// Keep in sync with src/layout.rs::PlaneState.
struct PlaneState {
    plane: vec4<f32>,
    has_plane: u32,
    running: u32,
    inliers: u32,
    hypothesis_inliers: u32,
}
