//! Host side of `shaders/spear_model.wgsl` (CPU twin: `src/cpu/spear_model.rs`).
//! Bindings: 0 params, 1 points, 2 labels, 3 spears. One workgroup per cluster.

use glam::Vec4;

use crate::error::{Error, Result};
use crate::gpu::context::{GpuContext, MAX_GROUPS_PER_DIM};
use crate::gpu::kernel::{storage, storage_init, submit_and_read, uniform, Bind, Kernel};
use crate::layout::{SpearModelParams, SpearOut};

pub struct SpearModel {
    pub kernel: Kernel,
}

impl SpearModel {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Bind::*;
        Ok(SpearModel {
            kernel: Kernel::new(ctx, "spear_model", &[Uniform, Read, Read, ReadWrite], &["main"])?,
        })
    }

    /// The models of clusters 0..n_clusters (the frame's one small readback).
    pub fn models(
        &self,
        ctx: &GpuContext,
        params: &SpearModelParams,
        points: &[Vec4],
        labels: &[u32],
    ) -> Result<Vec<SpearOut>> {
        let nc = params.n_clusters;
        if nc == 0 || params.n_points == 0 {
            return Ok(vec![SpearOut::default(); nc as usize]);
        }
        if nc > MAX_GROUPS_PER_DIM
            || params.n_bands as usize > crate::cpu::spear_model::MAX_BANDS
            || params.n_bands == 0
        {
            return Err(Error::Config(format!(
                "spear_model: {nc} clusters and {} bands (at most {MAX_GROUPS_PER_DIM} and 16)",
                params.n_bands
            )));
        }
        let pbuf = uniform(ctx, "spear params", params);
        let pts = storage_init(ctx, "spear points", points);
        let lab = storage_init(ctx, "spear labels", labels);
        let out = storage(ctx, "spear out", nc as u64 * std::mem::size_of::<SpearOut>() as u64);
        let bg = self.kernel.bind_group(ctx, &[&pbuf, &pts, &lab, &out]);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        ctx.scoped("spear_model", || {
            self.kernel.dispatch(&mut enc, "main", &bg, (nc, 1, 1))
        })??;
        submit_and_read(ctx, enc, &out, nc as usize)
    }
}
