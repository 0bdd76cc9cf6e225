//! Host side of `shaders/mhm_normals.wgsl` (CPU twin: `src/cpu/mhm_normals.rs`).
//! Bindings: 0 params, 1 cloud, 2 normals, 3 samples.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, Bind, Kernel};

pub struct MhmNormals {
    pub kernel: Kernel,
}

impl MhmNormals {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(MhmNormals {
            kernel: Kernel::new(ctx, "mhm_normals", &[Uniform, Read, ReadWrite, ReadWrite], &["main"])?,
        })
    }

    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n_samples: u32) -> Result<()> {
        self.kernel.dispatch(enc, "main", bg, groups_1d(n_samples))
    }
}
