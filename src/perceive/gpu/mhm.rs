//! MHM's soil plane inside the GPU frame's one submission (thesis section
//! 3.3.4), as `soil::mhm_finish` does it on the CPU: mhm_normals →
//! mhm_group → mhm_select (l_max and its members' moments) → plane_solve's
//! `solve` (the members' plane) → `refine_rounds` × [plane_fit over an even
//! subsample of the cloud → `solve`] → plane_fit over the whole cloud →
//! `finish` (the inlier count). Every size is known on the host (MHM reads
//! the organised cloud, not the compacted valid points), so each step has
//! its own uniform and bind group; the plane, its state and the partials
//! are the frame's, shared with RANSAC's path.

use crate::error::{Error, Result};
use crate::gpu::context::{GpuContext, MAX_GROUPS_PER_DIM, WG_SIZE};
use crate::gpu::kernel::{storage, uniform};
use crate::gpu::plane_solve::PlaneSolve;
use crate::layout::{MhmParams, PlaneFitParams, PlaneSolveParams};
use crate::soil::gpu::SoilKernels;
use crate::soil::{self, MhmConfig};

/// The frame's buffers MHM reads and writes (bindings of plane_fit and plane_solve).
pub(super) struct Shared<'a> {
    /// The organised cloud (depth_to_points' output).
    pub points: &'a wgpu::Buffer,
    pub partials: &'a wgpu::Buffer,
    pub plane: &'a wgpu::Buffer,
    pub state: &'a wgpu::Buffer,
    /// plane_solve's `args` binding (written by `args_main` only, which MHM does not run).
    pub args: &'a wgpu::Buffer,
}

pub(super) struct MhmFrame {
    n_samples: u32,
    n_points: u32,
    n_sub: u32,
    refine_rounds: u32,
    counts: wgpu::Buffer,
    bg_normals: wgpu::BindGroup,
    bg_group: wgpu::BindGroup,
    bg_select: wgpu::BindGroup,
    bg_fit_sub: wgpu::BindGroup,
    bg_fit_all: wgpu::BindGroup,
    bg_solve_members: wgpu::BindGroup,
    bg_solve_sub: wgpu::BindGroup,
    bg_solve_all: wgpu::BindGroup,
}

impl MhmFrame {
    /// The MHM settings for `width x height` frames, refused before any
    /// buffer is made when out of range or over one dispatch row of samples.
    pub(super) fn check(cfg: &MhmConfig, width: u32, height: u32) -> Result<MhmParams> {
        cfg.validate()?;
        let params = soil::mhm_params(cfg, width, height);
        let ns = params.n_samples();
        if ns.div_ceil(WG_SIZE) > MAX_GROUPS_PER_DIM {
            return Err(Error::Config(format!(
                "MHM's sample grid of {ns} samples is over one dispatch row ({} samples): raise soil.mhm alpha or beta",
                MAX_GROUPS_PER_DIM as u64 * WG_SIZE as u64
            )));
        }
        Ok(params)
    }

    pub(super) fn new(
        c: &GpuContext,
        k: &SoilKernels,
        solve: &PlaneSolve,
        cfg: &MhmConfig,
        (width, height): (u32, u32),
        b: Shared<'_>,
    ) -> Result<Self> {
        let params = Self::check(cfg, width, height)?;
        let ns = params.n_samples();
        let n = width * height;
        // soil::mhm_finish's subsample: every stride-th point.
        let stride = (n / cfg.refine_points.max(1)).max(1);
        let n_sub = n.div_ceil(stride);
        let pbuf = uniform(c, "frame mhm params", &params);
        let normals = storage(c, "frame mhm normals", ns as u64 * 16);
        let samples = storage(c, "frame mhm samples", ns as u64 * 16);
        let counts = storage(c, "frame mhm counts", ns as u64 * 4);
        let best = storage(c, "frame mhm best", 16);
        let fit = |label: &str, n_points: u32, stride: u32| {
            let p = uniform(
                c,
                label,
                &PlaneFitParams {
                    n_points,
                    stride,
                    ..Default::default()
                },
            );
            k.fit.kernel.bind_group(c, &[&p, b.plane, b.points, b.partials])
        };
        let solve_bg = |label: &str, n_points: u32| {
            let p = uniform(
                c,
                label,
                &PlaneSolveParams {
                    n_points,
                    threshold: cfg.threshold,
                    ..Default::default()
                },
            );
            solve
                .kernel
                .bind_group(c, &[&p, &best, b.partials, b.plane, b.state, b.args])
        };
        Ok(MhmFrame {
            n_samples: ns,
            n_points: n,
            n_sub,
            refine_rounds: cfg.refine_rounds,
            bg_normals: k.normals.kernel.bind_group(c, &[&pbuf, b.points, &normals, &samples]),
            bg_group: k.group.kernel.bind_group(c, &[&pbuf, &normals, &samples, &counts]),
            bg_select: k.select.kernel.bind_group(
                c,
                &[&pbuf, &normals, &samples, &counts, &best, b.plane, b.state, b.partials],
            ),
            bg_fit_sub: fit("frame mhm refine params", n_sub, stride),
            bg_fit_all: fit("frame mhm count params", n, 1),
            bg_solve_members: solve_bg("frame mhm members' solve", ns),
            bg_solve_sub: solve_bg("frame mhm refine solve", n_sub),
            bg_solve_all: solve_bg("frame mhm count solve", n),
            counts,
        })
    }

    /// Record the soil plane into `e`: the frame's `state` holds it after.
    pub(super) fn record(&self, e: &mut wgpu::CommandEncoder, k: &SoilKernels, solve: &PlaneSolve) -> Result<()> {
        let one = (1, 1, 1);
        k.normals.dispatch(e, &self.bg_normals, self.n_samples)?;
        e.clear_buffer(&self.counts, 0, None);
        k.group.dispatch(e, &self.bg_group, self.n_samples)?;
        k.select.dispatch(e, &self.bg_select, self.n_samples)?;
        solve.kernel.dispatch(e, "solve", &self.bg_solve_members, one)?;
        for _ in 0..self.refine_rounds {
            k.fit.dispatch(e, &self.bg_fit_sub, self.n_sub)?;
            solve.kernel.dispatch(e, "solve", &self.bg_solve_sub, one)?;
        }
        k.fit.dispatch(e, &self.bg_fit_all, self.n_points)?;
        solve.kernel.dispatch(e, "finish", &self.bg_solve_all, one)
    }
}
