//! Host side of `shaders/residual.wgsl` (CPU twin: `src/cpu/residual.rs`).
//! Bindings: 0 params, 1 points, 2 rgb_of, 3 boxes, 4 bits, 5 out_points,
//! 6 group_counts, 7 total.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, Bind, Kernel};

pub struct Residual {
    pub kernel: Kernel,
}

impl Residual {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(Residual {
            kernel: Kernel::new(
                ctx,
                "residual",
                &[Uniform, Read, Read, Read, Read, ReadWrite, ReadWrite, ReadWrite],
                &["count", "scan", "scatter"],
            )?,
        })
    }

    /// Record count, scan and scatter over `n` pixels.
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n: u32) -> Result<()> {
        let g = groups_1d(n);
        self.kernel.dispatch(enc, "count", bg, g)?;
        self.kernel.dispatch(enc, "scan", bg, (1, 1, 1))?;
        self.kernel.dispatch(enc, "scatter", bg, g)
    }
}
