//! Host side of `shaders/plane_solve.wgsl` (CPU twin: `src/cpu/plane_solve.rs`).
//! Bindings: 0 params, 1 best, 2 partials, 3 plane, 4 state, 5 args.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{Bind, Kernel};

pub struct PlaneSolve {
    pub kernel: Kernel,
}

impl PlaneSolve {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(PlaneSolve {
            kernel: Kernel::new(
                ctx,
                "plane_solve",
                &[Uniform, Read, Read, ReadWrite, ReadWrite, ReadWrite],
                &["args_main", "start", "solve", "finish"],
            )?,
        })
    }
}
