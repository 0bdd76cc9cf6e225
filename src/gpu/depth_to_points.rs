//! Host side of `shaders/depth_to_points.wgsl` (CPU twin: `src/cpu/depth_to_points.rs`).
//!
//! Bindings (= shader order = CPU argument order): 0 params (uniform),
//! 1 depth (u16 pairs packed in u32), 2 rays, 3 points (out).
//! [`DepthToPoints`] is built once per device; [`DepthToPointsBuffers`] once
//! per frame size and reused frame after frame.

use glam::Vec4;

use crate::calib::RayTable;
use crate::error::{Error, Result};
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, storage, uniform, Bind, Kernel};
use crate::layout::DepthToPointsParams;

/// The compiled kernel.
pub struct DepthToPoints {
    kernel: Kernel,
}

/// Buffers for one frame size.
pub struct DepthToPointsBuffers {
    pub width: u32,
    pub height: u32,
    params: wgpu::Buffer,
    depth: wgpu::Buffer,
    rays: wgpu::Buffer,
    /// The organised cloud, `width * height` vec4, left on the GPU for later stages.
    pub points: wgpu::Buffer,
    staging: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

impl DepthToPoints {
    /// Compile the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(DepthToPoints {
            kernel: Kernel::new(ctx, "depth_to_points", &[Uniform, Read, Read, ReadWrite], &["main"])?,
        })
    }

    /// Buffers for frames of `width x height`.
    pub fn buffers(&self, ctx: &GpuContext, width: u32, height: u32) -> Result<DepthToPointsBuffers> {
        let n = width as u64 * height as u64;
        if n == 0 {
            return Err(Error::Frame(format!("depth_to_points: empty frame {width}x{height}")));
        }
        let point_bytes = n * 16;
        if point_bytes > ctx.device.limits().max_storage_buffer_binding_size {
            return Err(Error::Gpu(format!(
                "depth_to_points: a {width}x{height} cloud ({point_bytes} bytes) exceeds the adapter's storage binding limit"
            )));
        }
        ctx.scoped("allocating depth_to_points buffers", || {
            let params = uniform(ctx, "d2p params", &DepthToPointsParams::default());
            let depth = storage(ctx, "d2p depth", n.div_ceil(2) * 4);
            let rays = storage(ctx, "d2p rays", point_bytes);
            let points = storage(ctx, "d2p points", point_bytes);
            let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("d2p staging"),
                size: point_bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let bind_group = self.kernel.bind_group(ctx, &[&params, &depth, &rays, &points]);
            DepthToPointsBuffers {
                width,
                height,
                params,
                depth,
                rays,
                points,
                staging,
                bind_group,
            }
        })
    }

    /// Record the kernel into `encoder`.
    pub fn dispatch(&self, encoder: &mut wgpu::CommandEncoder, bufs: &DepthToPointsBuffers) -> Result<()> {
        self.kernel
            .dispatch(encoder, "main", &bufs.bind_group, groups_1d(bufs.width * bufs.height))
    }

    /// Upload one frame, run the kernel, wait, and read the cloud back.
    /// For tests and one-shot commands; the pipeline keeps points on the GPU.
    pub fn run(
        &self,
        ctx: &GpuContext,
        bufs: &DepthToPointsBuffers,
        params: &DepthToPointsParams,
        depth: &[u16],
    ) -> Result<Vec<Vec4>> {
        bufs.write_params(ctx, params)?;
        bufs.write_depth(ctx, depth)?;
        let n = bufs.len();
        ctx.scoped("running depth_to_points", || -> Result<()> {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            self.dispatch(&mut enc, bufs)?;
            enc.copy_buffer_to_buffer(&bufs.points, 0, &bufs.staging, 0, (n * 16) as u64);
            ctx.submit(enc.finish());
            Ok(())
        })??;
        ctx.read_mapped::<Vec4>(&bufs.staging, n)
    }
}

impl DepthToPointsBuffers {
    /// Pixels per frame.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// True for a zero-pixel frame (never: `buffers` refuses them).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Upload the uniform; its size must match these buffers.
    pub fn write_params(&self, ctx: &GpuContext, params: &DepthToPointsParams) -> Result<()> {
        if (params.width, params.height) != (self.width, self.height) {
            return Err(Error::Frame(format!(
                "depth_to_points: params for {}x{} given to buffers of {}x{}",
                params.width, params.height, self.width, self.height
            )));
        }
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(params));
        Ok(())
    }

    /// Upload the ray table (once per calibration).
    pub fn write_rays(&self, ctx: &GpuContext, rays: &RayTable) -> Result<()> {
        if (rays.width, rays.height) != (self.width, self.height) {
            return Err(Error::Frame(format!(
                "depth_to_points: ray table of {}x{} given to buffers of {}x{}",
                rays.width, rays.height, self.width, self.height
            )));
        }
        ctx.queue.write_buffer(&self.rays, 0, bytemuck::cast_slice(&rays.rays));
        Ok(())
    }

    /// Upload one depth frame (no allocation: an odd last sample is padded in place).
    pub fn write_depth(&self, ctx: &GpuContext, depth: &[u16]) -> Result<()> {
        if depth.len() != self.len() {
            return Err(Error::Frame(format!(
                "depth_to_points: {} depth samples given to buffers of {}x{}",
                depth.len(),
                self.width,
                self.height
            )));
        }
        let even = depth.len() & !1;
        if even > 0 {
            ctx.queue
                .write_buffer(&self.depth, 0, bytemuck::cast_slice(&depth[..even]));
        }
        if even < depth.len() {
            let last = [depth[even], 0u16];
            ctx.queue
                .write_buffer(&self.depth, (even * 2) as u64, bytemuck::cast_slice(&last));
        }
        Ok(())
    }
}
