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

/// Every shared struct, for the layout test.
pub fn all() -> Vec<StructLayout> {
    vec![DepthToPointsParams::layout()]
}

impl DepthToPointsParams {
    /// The uniform for a camera's ray table and the cloud settings.
    pub fn new(rays: &crate::calib::RayTable, cfg: &crate::config::CloudConfig) -> Self {
        let (crop_enabled, rows, lo, hi) = match &cfg.crop {
            Some(c) => (1, c.bed_from_camera, c.min, c.max),
            None => (0, [[0.0; 4]; 3], [0.0; 3], [0.0; 3]),
        };
        DepthToPointsParams {
            width: rays.width,
            height: rays.height,
            crop_enabled,
            depth_scale: rays.depth_scale,
            z_min: cfg.z_min,
            z_max: cfg.z_max,
            bed_row0: rows[0],
            bed_row1: rows[1],
            bed_row2: rows[2],
            crop_min: [lo[0], lo[1], lo[2], 0.0],
            crop_max: [hi[0], hi[1], hi[2], 0.0],
            ..Default::default()
        }
    }
}
