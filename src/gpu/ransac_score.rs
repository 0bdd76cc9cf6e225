//! Host side of `shaders/ransac_score.wgsl` (CPU twin: `src/cpu/ransac_score.rs`).
//! Bindings: 0 params, 1 points, 2 hypotheses, 3 counts, 4 costs, 5 best, 6 plane.

use crate::error::Result;
use crate::gpu::context::{GpuContext, WG_SIZE};
use crate::gpu::kernel::{Bind, Kernel};

pub use crate::cpu::ransac_score::SCORE_PER;

pub struct RansacScore {
    pub kernel: Kernel,
}

impl RansacScore {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(RansacScore {
            kernel: Kernel::new(
                ctx,
                "ransac_score",
                &[Uniform, Read, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite],
                &["score", "select_best"],
            )?,
        })
    }

    /// Record scoring (x: scored points, y: hypotheses) then selection. The
    /// host zeroes counts and costs first (`CommandEncoder::clear_buffer`).
    pub fn dispatch(
        &self,
        enc: &mut wgpu::CommandEncoder,
        bg: &wgpu::BindGroup,
        scored: u32,
        n_hypotheses: u32,
    ) -> Result<()> {
        self.kernel.dispatch(
            enc,
            "score",
            bg,
            (scored.div_ceil(WG_SIZE * SCORE_PER), n_hypotheses, 1),
        )?;
        self.kernel.dispatch(enc, "select_best", bg, (1, 1, 1))
    }
}
