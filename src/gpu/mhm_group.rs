//! Host side of `shaders/mhm_group.wgsl` (CPU twin: `src/cpu/mhm_group.rs`).
//! Bindings: 0 params, 1 normals, 2 samples, 3 counts.

use crate::error::{Error, Result};
use crate::gpu::context::{GpuContext, MAX_GROUPS_PER_DIM, WG_SIZE};
use crate::gpu::kernel::{Bind, Kernel};

/// Members each invocation tests (keep in sync with the shader's CHUNK).
pub const CHUNK: u32 = 4096;

pub struct MhmGroup {
    pub kernel: Kernel,
}

impl MhmGroup {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(MhmGroup {
            kernel: Kernel::new(ctx, "mhm_group", &[Uniform, Read, Read, ReadWrite], &["main"])?,
        })
    }

    /// Record the counts of `n` samples (counts zeroed by the host).
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, bg: &wgpu::BindGroup, n: u32) -> Result<()> {
        let x = n.div_ceil(WG_SIZE);
        if x > MAX_GROUPS_PER_DIM {
            return Err(Error::Frame(format!("mhm_group: {n} samples exceed one dispatch row")));
        }
        self.kernel.dispatch(enc, "main", bg, (x, n.div_ceil(CHUNK), 1))
    }
}
