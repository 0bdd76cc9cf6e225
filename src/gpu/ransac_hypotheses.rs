//! Host side of `shaders/ransac_hypotheses.wgsl` (CPU twin: `src/cpu/ransac_hypotheses.rs`).
//! Bindings: 0 params, 1 points, 2 hypotheses.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, Bind, Kernel};

pub struct RansacHypotheses {
    pub kernel: Kernel,
}

impl RansacHypotheses {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(RansacHypotheses {
            kernel: Kernel::new(ctx, "ransac_hypotheses", &[Uniform, Read, ReadWrite], &["main"])?,
        })
    }

    /// Record the kernel for `n_hypotheses` hypotheses.
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n_hypotheses: u32) -> Result<()> {
        self.kernel.dispatch(enc, "main", bg, groups_1d(n_hypotheses))
    }
}
