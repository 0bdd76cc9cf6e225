//! Host side of `shaders/mask_warp.wgsl` (CPU twin: `src/cpu/mask_warp.rs`).
//! Bindings: 0 params, 1 rgb_of, 2 boxes, 3 points, 4 out.

use glam::{Vec2, Vec4};

use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{groups_1d, storage, storage_init, submit_and_read, uniform, Bind, Kernel};
use crate::layout::MaskWarpParams;

pub struct MaskWarp {
    pub kernel: Kernel,
}

impl MaskWarp {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(MaskWarp {
            kernel: Kernel::new(ctx, "mask_warp", &[Uniform, Read, Read, Read, ReadWrite], &["main"])?,
        })
    }

    /// The masked cloud.
    pub fn run(
        &self,
        ctx: &GpuContext,
        params: &MaskWarpParams,
        rgb_of: &[Vec2],
        boxes: &[Vec4],
        points: &[Vec4],
    ) -> Result<Vec<Vec4>> {
        let n = params.n_pixels as usize;
        crate::cpu::mask_warp::check_lengths(params, rgb_of.len(), boxes.len(), points.len(), n)?;
        if n == 0 {
            return Ok(Vec::new());
        }
        // A storage binding may not be empty: one degenerate box stands in for none.
        let none = [Vec4::new(1.0, 1.0, 0.0, 0.0)];
        let boxes = if boxes.is_empty() { &none[..] } else { boxes };
        let pbuf = uniform(ctx, "mask params", params);
        let tab = storage_init(ctx, "mask rgb_of", rgb_of);
        let bx = storage_init(ctx, "mask boxes", boxes);
        let pts = storage_init(ctx, "mask points", points);
        let out = storage(ctx, "mask out", n as u64 * 16);
        let bg = self.kernel.bind_group(ctx, &[&pbuf, &tab, &bx, &pts, &out]);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("mask_warp", || {
            self.kernel.dispatch(&mut enc, "main", &bg, groups_1d(n as u32))
        })??;
        submit_and_read(ctx, enc, &out, n)
    }
}
