//! GPU backend: the wgpu context and one host module per kernel (the shader
//! of the same name lives in `shaders/`, its CPU twin in `src/cpu/`).

pub mod context;
pub mod depth_to_points;
pub mod shaders;

pub use context::{GpuContext, GpuOptions};
