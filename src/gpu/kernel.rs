//! The common machinery of every kernel host module: a bind-group layout
//! from a list of binding kinds (the shader's binding order), one compute
//! pipeline per entry point, bind groups, buffer helpers and dispatch.

use crate::error::{Error, Result};
use crate::gpu::context::GpuContext;

/// How a binding is used (its position in the list is its `@binding`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bind {
    Uniform,
    Read,
    ReadWrite,
}

/// A shader's pipelines and their shared bind-group layout.
pub struct Kernel {
    pub name: &'static str,
    pub layout: wgpu::BindGroupLayout,
    pipelines: Vec<(&'static str, wgpu::ComputePipeline)>,
}

impl Kernel {
    /// Compile `shaders/NAME.wgsl` and build a pipeline for each entry point.
    pub fn new(ctx: &GpuContext, name: &'static str, binds: &[Bind], entries: &[&'static str]) -> Result<Self> {
        let module = ctx.shader(name)?;
        ctx.scoped(&format!("creating the {name} pipelines"), || {
            let layout_entries: Vec<wgpu::BindGroupLayoutEntry> = binds
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                    binding: i as u32,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: match b {
                            Bind::Uniform => wgpu::BufferBindingType::Uniform,
                            Bind::Read => wgpu::BufferBindingType::Storage { read_only: true },
                            Bind::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let layout = ctx.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(name),
                entries: &layout_entries,
            });
            let pl = ctx.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(name),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipelines = entries
                .iter()
                .map(|&e| {
                    let p = ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some(e),
                        layout: Some(&pl),
                        module: &module,
                        entry_point: Some(e),
                        compilation_options: Default::default(),
                        cache: None,
                    });
                    (e, p)
                })
                .collect();
            Kernel {
                name,
                layout,
                pipelines,
            }
        })
    }

    /// A bind group of `buffers`, in binding order.
    pub fn bind_group(&self, ctx: &GpuContext, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.name),
            layout: &self.layout,
            entries: &entries,
        })
    }

    fn pipeline(&self, entry: &str) -> Result<&wgpu::ComputePipeline> {
        self.pipelines
            .iter()
            .find(|(e, _)| *e == entry)
            .map(|(_, p)| p)
            .ok_or_else(|| Error::Gpu(format!("{}: no entry point {entry:?}", self.name)))
    }

    /// Record entry point `entry` over a `groups` grid.
    pub fn dispatch(
        &self,
        enc: &mut wgpu::CommandEncoder,
        entry: &str,
        bg: &wgpu::BindGroup,
        groups: (u32, u32, u32),
    ) -> Result<()> {
        let p = self.pipeline(entry)?;
        if groups.0 == 0 || groups.1 == 0 || groups.2 == 0 {
            return Ok(());
        }
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(entry),
            timestamp_writes: None,
        });
        pass.set_pipeline(p);
        pass.set_bind_group(0, bg, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, groups.2);
        Ok(())
    }
}

impl Kernel {
    /// Record entry point `entry` with its grid read from `args` at `offset`
    /// (three u32 workgroup counts written by an earlier kernel).
    pub fn dispatch_indirect(
        &self,
        enc: &mut wgpu::CommandEncoder,
        entry: &str,
        bg: &wgpu::BindGroup,
        args: &wgpu::Buffer,
        offset: u64,
    ) -> Result<()> {
        let p = self.pipeline(entry)?;
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(entry),
            timestamp_writes: None,
        });
        pass.set_pipeline(p);
        pass.set_bind_group(0, bg, &[]);
        pass.dispatch_workgroups_indirect(args, offset);
        Ok(())
    }
}

/// A storage buffer that can also hold indirect-dispatch arguments.
pub fn storage_indirect(ctx: &GpuContext, label: &str, bytes: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::INDIRECT
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// A storage buffer of `bytes` (at least 16), copyable both ways.
pub fn storage(ctx: &GpuContext, label: &str, bytes: u64) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// A storage buffer holding `data`.
pub fn storage_init<T: bytemuck::Pod>(ctx: &GpuContext, label: &str, data: &[T]) -> wgpu::Buffer {
    let b = storage(ctx, label, std::mem::size_of_val(data) as u64);
    if !data.is_empty() {
        ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(data));
    }
    b
}

/// A uniform buffer holding `value`.
pub fn uniform<T: bytemuck::Pod>(ctx: &GpuContext, label: &str, value: &T) -> wgpu::Buffer {
    ctx.buffer_init(
        label,
        bytemuck::bytes_of(value),
        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    )
}

/// Submit `enc` plus a copy of the first `len` elements of `src`, wait, and
/// return them (tests and one-shot commands; the pipeline reads back once a frame).
pub fn submit_and_read<T: bytemuck::Pod>(
    ctx: &GpuContext,
    mut enc: wgpu::CommandEncoder,
    src: &wgpu::Buffer,
    len: usize,
) -> Result<Vec<T>> {
    let bytes = (len * std::mem::size_of::<T>()) as u64;
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: bytes.max(4).next_multiple_of(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    if bytes > 0 {
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, bytes.next_multiple_of(4).min(src.size()));
    }
    ctx.submit(enc.finish());
    ctx.read_mapped(&staging, len)
}

/// Workgroup grid of a 1-D kernel over `n` items.
pub fn groups_1d(n: u32) -> (u32, u32, u32) {
    let (x, y) = crate::gpu::context::grid_1d(n);
    (x, y, 1)
}
