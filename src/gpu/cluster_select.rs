//! Host side of `shaders/cluster_select.wgsl` (CPU twin: `src/cpu/cluster_select.rs`).
//! Bindings: 0 params, 1 points, 2 uf, 3 group_counts, 4 clusters, 5 labels,
//! 6 keep, 7 info.

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{Bind, Kernel};

/// Words of the `info` buffer (see the shader).
pub const INFO_WORDS: u64 = (std::mem::size_of::<crate::layout::ClusterInfo>() / 4) as u64;

pub struct ClusterSelect {
    pub kernel: Kernel,
}

impl ClusterSelect {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(ClusterSelect {
            kernel: Kernel::new(
                ctx,
                "cluster_select",
                &[Uniform, Read, Read, ReadWrite, ReadWrite, ReadWrite, Read, ReadWrite],
                &[
                    "reset",
                    "bounds",
                    "origin",
                    "link_args",
                    "count",
                    "scan",
                    "assign",
                    "relabel",
                    "drop_flying",
                ],
            )?,
        })
    }
}
