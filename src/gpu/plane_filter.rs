//! Host side of `shaders/plane_filter.wgsl` (CPU twin: `src/cpu/plane_filter.rs`).
//! Bindings: 0 params, 1 points, 2 out_points, 3 out_index, 4 group_counts, 5 total.

use crate::error::Result;
use crate::gpu::context::{GpuContext, WG_SIZE};
use crate::gpu::kernel::{groups_1d, storage, uniform, Bind, Kernel};
use crate::layout::PlaneFilterParams;

/// The three-pass compaction kernel.
pub struct PlaneFilter {
    pub kernel: Kernel,
}

/// Buffers of one run: outputs stay on the GPU for later stages.
pub struct PlaneFilterBuffers {
    pub params: wgpu::Buffer,
    pub out_points: wgpu::Buffer,
    pub out_index: wgpu::Buffer,
    pub group_counts: wgpu::Buffer,
    /// [kept, groups_x, 1, 1]: the count and indirect-dispatch arguments.
    pub total: wgpu::Buffer,
    pub bind_group: wgpu::BindGroup,
    pub n: u32,
}

impl PlaneFilter {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(PlaneFilter {
            kernel: Kernel::new(
                ctx,
                "plane_filter",
                &[Uniform, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite],
                &["count", "scan", "scatter"],
            )?,
        })
    }

    /// Buffers for compacting `points` (n = params.n_points).
    pub fn buffers(&self, ctx: &GpuContext, params: &PlaneFilterParams, points: &wgpu::Buffer) -> PlaneFilterBuffers {
        let n = params.n_points;
        let p = uniform(ctx, "plane_filter params", params);
        let out_points = storage(ctx, "plane_filter out_points", n as u64 * 16);
        let out_index = storage(ctx, "plane_filter out_index", n as u64 * 4);
        let group_counts = storage(ctx, "plane_filter group_counts", n.div_ceil(WG_SIZE) as u64 * 4);
        let total = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("plane_filter total"),
            size: 16,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::INDIRECT
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = self
            .kernel
            .bind_group(ctx, &[&p, points, &out_points, &out_index, &group_counts, &total]);
        PlaneFilterBuffers {
            params: p,
            out_points,
            out_index,
            group_counts,
            total,
            bind_group,
            n,
        }
    }

    /// Record count, scan and scatter.
    pub fn dispatch(&self, enc: &mut wgpu::CommandEncoder, b: &PlaneFilterBuffers) -> Result<()> {
        let g = groups_1d(b.n);
        self.kernel.dispatch(enc, "count", &b.bind_group, g)?;
        self.kernel.dispatch(enc, "scan", &b.bind_group, (1, 1, 1))?;
        self.kernel.dispatch(enc, "scatter", &b.bind_group, g)
    }
}
