//! Host side of `shaders/plane_fit.wgsl` (CPU twin and the shared solve: `src/cpu/plane_fit.rs`).
//! Bindings: 0 params, 1 plane, 2 points, 3 partials.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, Bind, Kernel};

pub struct PlaneFit {
    pub kernel: Kernel,
}

impl PlaneFit {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(PlaneFit {
            kernel: Kernel::new(ctx, "plane_fit", &[Uniform, Read, Read, ReadWrite], &["main"])?,
        })
    }

    /// Record the reduction of `n` points (one partial per 256).
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n: u32) -> Result<()> {
        self.kernel.dispatch(enc, "main", bg, groups_1d(n))
    }
}
