//! Host side of `shaders/mhm_select.wgsl` (CPU twin: `src/cpu/mhm_select.rs`).
//! Bindings: 0 params, 1 normals, 2 samples, 3 counts, 4 best, 5 plane,
//! 6 state, 7 partials.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, Bind, Kernel};

pub struct MhmSelect {
    pub kernel: Kernel,
}

impl MhmSelect {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(MhmSelect {
            kernel: Kernel::new(
                ctx,
                "mhm_select",
                &[Uniform, Read, Read, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite],
                &["select_main", "moments"],
            )?,
        })
    }

    /// Record l_max's choice and its members' moments over `n` samples.
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n: u32) -> Result<()> {
        self.kernel.dispatch(enc, "select_main", bg, (1, 1, 1))?;
        self.kernel.dispatch(enc, "moments", bg, groups_1d(n))
    }
}
