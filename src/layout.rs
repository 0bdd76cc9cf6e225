//! Structs the GPU reads, defined once in Rust as `#[repr(C)]` bytemuck `Pod`.
//!
//! Each one has a WGSL twin of the same name in the shader named beside it
//! (keep them in sync: `kernels_tests/layout.rs` checks every struct listed
//! in [`all`] against the layout naga reports for its shader, field by field).

use bytemuck::{Pod, Zeroable};

/// One field of a shared struct as Rust lays it out.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
}

/// A shared struct as Rust lays it out, with the shader that declares its twin.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StructLayout {
    pub name: &'static str,
    pub shader: &'static str,
    pub size: usize,
    pub fields: Vec<FieldLayout>,
}

/// Size of a field, through a projection closure (no value needed).
pub fn field_size<T, F>(_project: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

macro_rules! shader_struct {
    ($ty:ident in $shader:literal { $($field:ident),* $(,)? }) => {
        impl $ty {
            /// This struct's Rust layout, for the layout test against its WGSL twin.
            pub fn layout() -> StructLayout {
                StructLayout {
                    name: stringify!($ty),
                    shader: $shader,
                    size: std::mem::size_of::<$ty>(),
                    fields: vec![$(FieldLayout {
                        name: stringify!($field),
                        offset: std::mem::offset_of!($ty, $field),
                        size: field_size(|s: &$ty| &s.$field),
                    }),*],
                }
            }
        }
    };
}

/// Uniform of `depth_to_points` (keep in sync with `shaders/depth_to_points.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct DepthToPointsParams {
    pub width: u32,
    pub height: u32,
    /// 1 when the crop box applies.
    pub crop_enabled: u32,
    pub _pad0: u32,
    /// Metres per raw depth unit.
    pub depth_scale: f32,
    pub z_min: f32,
    pub z_max: f32,
    pub _pad1: f32,
    /// Rows of the camera → bed rigid transform.
    pub bed_row0: [f32; 4],
    pub bed_row1: [f32; 4],
    pub bed_row2: [f32; 4],
    /// Crop box corners in the bed frame (w unused).
    pub crop_min: [f32; 4],
    pub crop_max: [f32; 4],
}
shader_struct!(DepthToPointsParams in "depth_to_points" {
    width, height, crop_enabled, _pad0, depth_scale, z_min, z_max, _pad1,
    bed_row0, bed_row1, bed_row2, crop_min, crop_max
});

/// Uniform of `cluster` (keep in sync with `shaders/cluster.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClusterParams {
    pub n_points: u32,
    /// Hash-table slots (a power of two).
    pub table_size: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    /// Voxel grid origin (xyz; w unused).
    pub origin: [f32; 4],
    /// κr².
    pub r2: f32,
    /// 1 / voxel edge (κr · `cpu::cluster::VOXEL_FRACTION`).
    pub inv_edge: f32,
    pub _pad2: u32,
    pub _pad3: u32,
}
shader_struct!(ClusterParams in "cluster" { n_points, table_size, _pad0, _pad1, origin, r2, inv_edge, _pad2, _pad3 });

/// Most mean-shift steps of `cp_filter` (`shift_steps`): the kernel has an
/// entry point and a pair of accumulators per step.
pub const MAX_SHIFT_STEPS: u32 = 4;

/// Uniform of `cp_filter` (keep in sync with `shaders/cp_filter.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CpFilterParams {
    /// The soil plane, unit normal towards the camera.
    pub plane: [f32; 4],
    pub n_points: u32,
    pub n_clusters: u32,
    pub n_bands: u32,
    /// Largest distance from the pilot point in the band plane, metres (at
    /// 1 m and nearer when `range_scaled`).
    pub threshold: f32,
    /// 1: the threshold is multiplied by max(1, pilot z / 1 m).
    pub range_scaled: u32,
    /// A band whose nearest point keeps less than this fraction of it is
    /// suspect (0: never).
    pub min_support: f32,
    /// A suspect band's pilot lies within `gate` x the threshold of the
    /// nearest trusted band's pilot.
    pub gate: f32,
    /// A kept point farther than this x the threshold from its band's mean
    /// depth is dropped (0: never).
    pub depth_trim: f32,
    /// Mean-shift steps of each band's window, 0 to 4 (0: the window stays
    /// on the pilot).
    pub shift_steps: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(CpFilterParams in "cp_filter" { plane, n_points, n_clusters, n_bands, threshold, range_scaled, min_support, gate, depth_trim, shift_steps, _pad0, _pad1, _pad2 });

/// Uniform of `mask_warp` (keep in sync with `shaders/mask_warp.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MaskWarpParams {
    pub n_pixels: u32,
    pub n_boxes: u32,
    /// Boxes grow by this many RGB pixels on every side.
    pub margin: f32,
    pub _pad: u32,
}
shader_struct!(MaskWarpParams in "mask_warp" { n_pixels, n_boxes, margin, _pad });

/// Uniform of `spear_model` (keep in sync with `shaders/spear_model.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SpearModelParams {
    pub plane: [f32; 4],
    pub n_points: u32,
    pub n_clusters: u32,
    /// Bands (n_m − 1), at most 16.
    pub n_bands: u32,
    pub surface_correction: u32,
    pub max_base_height: f32,
    /// Lowest centroids the base line is fitted through (2 = the thesis' q1 → q0).
    pub base_fit_bands: u32,
    /// tan of the largest lean a base line may have before the base drops
    /// straight down from q0.
    pub max_lean_tan: f32,
    /// The base line's ridge at 1 m and one point per band, m²
    /// (`SpearModelConfig::lean_lambda_1m`); × z³ / n̄ per cluster.
    pub lean_lambda_1m: f32,
}
shader_struct!(SpearModelParams in "spear_model" {
    plane, n_points, n_clusters, n_bands, surface_correction, max_base_height, base_fit_bands, max_lean_tan, lean_lambda_1m
});

/// One cluster's model as the GPU writes it (keep in sync with `shaders/spear_model.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SpearOut {
    /// Base point, camera frame (w = 1).
    pub base: [f32; 4],
    pub top: [f32; 4],
    pub length: f32,
    pub z_height: f32,
    pub n_points: u32,
    /// 1 for a model, 2 for a fragment's (its lowest point is higher than
    /// `max_base_height` above the soil: `spear::stack` joins it to the
    /// spear below it or drops it), 0 for a flat or empty cluster.
    pub valid: u32,
    /// Non-empty bands: the first `n_widths` entries of `widths` hold widths.
    pub n_widths: u32,
    /// Height of the cluster's lowest point above the soil plane.
    pub bottom: f32,
    pub _pad1: u32,
    pub _pad2: u32,
    /// Band widths, bottom to top (non-empty bands only).
    pub widths: [f32; 16],
}
shader_struct!(SpearOut in "spear_model" { base, top, length, z_height, n_points, valid, n_widths, bottom, _pad1, _pad2, widths });

/// Uniform of `plane_solve` (keep in sync with `shaders/plane_solve.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PlaneSolveParams {
    /// Valid points (patched on the GPU from the compaction's count).
    pub n_points: u32,
    /// As [`RansacParams::n_samples`].
    pub n_samples: u32,
    pub n_hypotheses: u32,
    /// Inlier distance ψ5, metres.
    pub threshold: f32,
    /// ψ6.
    pub min_inlier_fraction: f32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(PlaneSolveParams in "plane_solve" {
    n_points, n_samples, n_hypotheses, threshold, min_inlier_fraction, _pad0, _pad1, _pad2
});

/// The soil plane as `plane_solve` leaves it on the GPU (keep in sync with `shaders/plane_state.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PlaneState {
    /// Unit normal towards the camera and d ≥ 0; (0, 0, 0, −1) when there is no plane.
    pub plane: [f32; 4],
    pub has_plane: u32,
    /// 1 while refinement rounds continue.
    pub running: u32,
    /// Inliers of the final plane.
    pub inliers: u32,
    /// Inliers of RANSAC's winning hypothesis (MHM: the size of l_max's group).
    pub hypothesis_inliers: u32,
}
shader_struct!(PlaneState in "plane_state" { plane, has_plane, running, inliers, hypothesis_inliers });

/// The GPU frame's cluster counters, `cluster_select`'s `info` (keep in sync
/// with `shaders/cluster_info.wgsl`). Two triples are indirect-dispatch
/// arguments: `cluster`'s link grid and `spear_model`'s.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClusterInfo {
    /// Clusters within the size limits.
    pub clusters: u32,
    /// Clusters kept (at most `max_clusters`).
    pub kept: u32,
    pub link_args: [u32; 3],
    pub model_args: [u32; 3],
    /// The residual points' lowest corner, order-preserving encoded.
    pub lowest: [u32; 3],
    pub _pad0: u32,
    /// The voxel grid's origin, metres.
    pub origin: [f32; 3],
    /// Slots of the hash table this frame uses.
    pub table_slots: u32,
    /// Points in the largest voxel, and residual points outside the grid.
    pub largest_voxel: u32,
    pub out_of_grid: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(ClusterInfo in "cluster_info" {
    clusters, kept, link_args, model_args, lowest, _pad0, origin, table_slots, largest_voxel, out_of_grid, _pad1, _pad2
});

/// A compaction's total and the indirect-dispatch arguments over it
/// (`plane_filter`'s and `residual`'s `total`; keep in sync with `shaders/readback.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CompactTotal {
    pub count: u32,
    pub args: [u32; 3],
}
shader_struct!(CompactTotal in "readback" { count, args });

/// The head of the GPU frame's one readback, as the recorded copies lay it
/// out (keep in sync with `shaders/readback.wgsl`); the kept clusters
/// (root, size) and the spear models follow it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct FrameReadback {
    pub valid: CompactTotal,
    pub state: PlaneState,
    pub residual: CompactTotal,
    pub info: ClusterInfo,
}
shader_struct!(FrameReadback in "readback" { valid, state, residual, info });

/// The plane `plane_solve` writes when a frame has none: every point lies below it.
pub const NO_PLANE: [f32; 4] = [0.0, 0.0, 0.0, -1.0];

/// Uniform of `residual` (keep in sync with `shaders/residual.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ResidualParams {
    /// The soil plane (patched on the GPU from `plane_solve`).
    pub plane: [f32; 4],
    /// The soil band below and above the plane, metres.
    pub below: f32,
    pub above: f32,
    /// Pixels of the organised cloud.
    pub n_points: u32,
    /// 0 none, 1 boxes through `rgb_of`, 2 per-pixel bits.
    pub mask: u32,
    pub n_boxes: u32,
    /// Boxes grow by this many RGB pixels on every side.
    pub margin: f32,
    /// The depth image's size (for `shift`'s reprojection).
    pub width: u32,
    pub height: u32,
    /// Where the camera was, in its present frame, when the boxes were made
    /// (xyz, metres; w = 1 to apply it): a point is looked up in the mask at
    /// the depth pixel it had then (mask 1 only).
    pub shift: [f32; 4],
    /// The depth camera: fx, fy, cx, cy (pixels).
    pub proj: [f32; 4],
    /// Its Brown-Conrady distortion: k1, k2, k3, k4 and p1, p2, k5, k6.
    pub dist_k: [f32; 4],
    pub dist_p: [f32; 4],
}
shader_struct!(ResidualParams in "residual" {
    plane, below, above, n_points, mask, n_boxes, margin, width, height, shift, proj, dist_k, dist_p
});

impl ResidualParams {
    /// Look points up `shift` metres away (camera frame; zero turns it off).
    pub fn set_shift(&mut self, shift: [f32; 3]) {
        let on = shift != [0.0; 3];
        self.shift = [shift[0], shift[1], shift[2], on as u32 as f32];
    }

    /// The camera fields of `calib` (shift off).
    pub fn with_camera(mut self, calib: &crate::calib::CameraCalibration) -> Self {
        let d = &calib.distortion;
        self.width = calib.width;
        self.height = calib.height;
        self.proj = [calib.fx as f32, calib.fy as f32, calib.cx as f32, calib.cy as f32];
        self.dist_k = [d.k1 as f32, d.k2 as f32, d.k3 as f32, d.k4 as f32];
        self.dist_p = [d.p1 as f32, d.p2 as f32, d.k5 as f32, d.k6 as f32];
        self
    }
}

/// Uniform of `cluster_select` (keep in sync with `shaders/cluster_select.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ClusterSelectParams {
    /// Residual points (patched on the GPU).
    pub n_points: u32,
    pub min_size: u32,
    pub max_size: u32,
    /// Clusters kept for the CP filter and the models.
    pub max_clusters: u32,
    /// Slots of the cluster kernel's hash table as allocated (a power of two).
    pub table_capacity: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(ClusterSelectParams in "cluster_select" {
    n_points, min_size, max_size, max_clusters, table_capacity, _pad0, _pad1, _pad2
});

/// Every shared struct, for the layout test.
pub fn all() -> Vec<StructLayout> {
    vec![
        DepthToPointsParams::layout(),
        Hypothesis::layout(),
        RansacParams::layout(),
        Moments::layout(),
        PlaneFitParams::layout(),
        PlaneFilterParams::layout(),
        MhmParams::layout(),
        ClusterParams::layout(),
        CpFilterParams::layout(),
        MaskWarpParams::layout(),
        SpearModelParams::layout(),
        SpearOut::layout(),
        PlaneSolveParams::layout(),
        PlaneState::layout(),
        ResidualParams::layout(),
        ClusterSelectParams::layout(),
        ClusterInfo::layout(),
        CompactTotal::layout(),
        FrameReadback::layout(),
    ]
}

/// A plane in point-normal form: `n` of any length, `p0` on the plane and
/// `t2nn` = threshold² · |n|², so that a point p is an inlier when
/// (n · (p − p0))² ≤ t2nn — a test with no square root or division, exact
/// and identical on both backends. `cost_scale` = 65535 / t2nn quantises the
/// MSAC cost. Keep in sync with `shaders/common.wgsl::Hypothesis`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Hypothesis {
    pub n: [f32; 3],
    /// 1 when the sample was not degenerate.
    pub valid: u32,
    pub p0: [f32; 3],
    pub t2nn: f32,
    pub cost_scale: f32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(Hypothesis in "common" { n, valid, p0, t2nn, cost_scale, _pad0, _pad1, _pad2 });

impl Hypothesis {
    /// A unit-normal plane (a, b, c, d) with inlier threshold `t`.
    pub fn from_plane(plane: [f32; 4], t: f32) -> Self {
        let n = [plane[0], plane[1], plane[2]];
        let nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
        let s = if nn > 0.0 { -plane[3] / nn } else { 0.0 };
        let t2nn = t * t * nn;
        Hypothesis {
            n,
            valid: (nn > 0.0) as u32,
            p0: [n[0] * s, n[1] * s, n[2] * s],
            t2nn,
            cost_scale: if t2nn > 0.0 { 65535.0 / t2nn } else { 0.0 },
            ..Default::default()
        }
    }
}

/// Uniform of `ransac_hypotheses` and `ransac_score` (keep in sync with their shaders).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RansacParams {
    /// Points in the compacted list.
    pub n_points: u32,
    pub n_hypotheses: u32,
    /// Points each hypothesis is scored on: the first `n_points` when this is
    /// 0 or at least `n_points`, else a seeded draw of this many.
    pub n_samples: u32,
    pub seed: u32,
    /// Inlier threshold ψ5, metres.
    pub threshold: f32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(RansacParams in "ransac_score" { n_points, n_hypotheses, n_samples, seed, threshold, _pad0, _pad1, _pad2 });

impl RansacParams {
    /// How many points a hypothesis is scored on.
    pub fn scored_points(&self) -> u32 {
        if self.n_samples == 0 || self.n_samples >= self.n_points {
            self.n_points
        } else {
            self.n_samples
        }
    }
}

/// Partial moments of the inliers of one workgroup's points, relative to the
/// plane's `p0` (keep in sync with `shaders/plane_fit.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Moments {
    pub count: u32,
    pub sx: f32,
    pub sy: f32,
    pub sz: f32,
    pub sxx: f32,
    pub sxy: f32,
    pub sxz: f32,
    pub syy: f32,
    pub syz: f32,
    pub szz: f32,
    pub _pad0: u32,
    pub _pad1: u32,
}
shader_struct!(Moments in "plane_fit" { count, sx, sy, sz, sxx, sxy, sxz, syy, syz, szz, _pad0, _pad1 });

impl Moments {
    /// Add offset `d`'s terms (f32, the kernels' order; the count is the caller's).
    #[inline]
    pub fn add_offset(&mut self, d: [f32; 3]) {
        self.sx += d[0];
        self.sy += d[1];
        self.sz += d[2];
        self.sxx += d[0] * d[0];
        self.sxy += d[0] * d[1];
        self.sxz += d[0] * d[2];
        self.syy += d[1] * d[1];
        self.syz += d[1] * d[2];
        self.szz += d[2] * d[2];
    }
}

/// Uniform of `plane_fit`: point `i < n_points` is `points[i * stride]`
/// (`stride` 0 or 1: every point; MHM's refinement takes an even subsample).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PlaneFitParams {
    pub n_points: u32,
    pub stride: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}
shader_struct!(PlaneFitParams in "plane_fit" { n_points, stride, _pad1, _pad2 });

/// Uniform of `plane_filter`: keep valid points outside the soil band
/// −below ≤ a x + b y + c z + d ≤ above of a unit-normal plane (`mode` 1),
/// or every valid point (`mode` 0).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PlaneFilterParams {
    pub plane: [f32; 4],
    pub below: f32,
    pub above: f32,
    pub mode: u32,
    pub n_points: u32,
}
shader_struct!(PlaneFilterParams in "plane_filter" { plane, below, above, mode, n_points });

/// Uniform of `mhm_normals` and `mhm_group` (keep in sync with their shaders).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MhmParams {
    pub width: u32,
    pub height: u32,
    /// Sample spacing along a row (columns), α.
    pub alpha: u32,
    /// Sample spacing along a column (rows), β.
    pub beta: u32,
    /// Window lengths of the k1 (down a column) and k2 (along a row) line fits, pixels.
    pub win_rows: u32,
    pub win_cols: u32,
    /// Fewest valid points a window needs.
    pub min_points: u32,
    pub n_cols: u32,
    pub n_rows: u32,
    /// ψ1 (cosine) and ψ2 (metres).
    pub psi1: f32,
    pub psi2: f32,
    pub _pad0: u32,
}
shader_struct!(MhmParams in "mhm_normals" {
    width, height, alpha, beta, win_rows, win_cols, min_points, n_cols, n_rows, psi1, psi2, _pad0
});

impl MhmParams {
    /// Number of grid samples.
    pub fn n_samples(&self) -> u32 {
        self.n_cols * self.n_rows
    }
}
