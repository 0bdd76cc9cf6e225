//! The soil-plane stage on the GPU: RANSAC (plane_filter → ransac_hypotheses
//! → ransac_score → plane_fit rounds) and MHM (mhm_normals → mhm_group).
//! The small decisions run on the host after tiny readbacks: the valid-point
//! count (4 bytes), the winner (60 bytes), each refinement round's partial
//! moments (48 bytes per 256 points), and for MHM the sample grid and its
//! group counts; the 3x3 solve and MHM's l_max selection are shared with the
//! CPU backend (`cpu::plane_fit`, `soil::mhm_finish`).

use glam::Vec4;

use crate::cpu::plane_fit::MomentSums;
use crate::error::Result;
use crate::gpu::context::GpuContext;
use crate::gpu::kernel::{storage, storage_init, submit_and_read, uniform};
use crate::gpu::{mhm_group, mhm_normals, mhm_select, plane_filter, plane_fit, ransac_hypotheses, ransac_score};
use crate::layout::{Hypothesis, Moments, PlaneFilterParams, PlaneFitParams};
use crate::soil::{self, MhmConfig, PlaneFit, RansacConfig};

/// Every soil kernel, compiled once.
pub struct SoilKernels {
    pub filter: plane_filter::PlaneFilter,
    pub hypotheses: ransac_hypotheses::RansacHypotheses,
    pub score: ransac_score::RansacScore,
    pub fit: plane_fit::PlaneFit,
    pub normals: mhm_normals::MhmNormals,
    pub group: mhm_group::MhmGroup,
    pub select: mhm_select::MhmSelect,
}

/// RANSAC's intermediate results, for the GPU-vs-CPU tests.
#[derive(Clone, Debug, Default)]
pub struct RansacTrace {
    pub n_points: u32,
    pub hypotheses: Vec<Hypothesis>,
    pub counts: Vec<u32>,
    pub costs: Vec<u32>,
    /// (index or u32::MAX, count, cost) as the GPU selected it.
    pub best: [u32; 3],
}

fn new_encoder(ctx: &GpuContext) -> wgpu::CommandEncoder {
    ctx.device.create_command_encoder(&Default::default())
}

impl SoilKernels {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(SoilKernels {
            filter: plane_filter::PlaneFilter::new(ctx)?,
            hypotheses: ransac_hypotheses::RansacHypotheses::new(ctx)?,
            score: ransac_score::RansacScore::new(ctx)?,
            fit: plane_fit::PlaneFit::new(ctx)?,
            normals: mhm_normals::MhmNormals::new(ctx)?,
            group: mhm_group::MhmGroup::new(ctx)?,
            select: mhm_select::MhmSelect::new(ctx)?,
        })
    }

    /// Compact the valid points of `points` on the GPU: (buffer, count).
    pub fn compact_valid(
        &self,
        ctx: &GpuContext,
        points: &wgpu::Buffer,
        n: u32,
    ) -> Result<(plane_filter::PlaneFilterBuffers, u32)> {
        let params = PlaneFilterParams {
            mode: 0,
            n_points: n,
            ..Default::default()
        };
        let b = self.filter.buffers(ctx, &params, points);
        let mut enc = new_encoder(ctx);
        ctx.scoped("plane_filter", || self.filter.dispatch(&mut enc, &b))??;
        let total = submit_and_read::<u32>(ctx, enc, &b.total, 1)?[0];
        Ok((b, total))
    }

    /// RANSAC over the valid points of `cloud`.
    pub fn ransac(&self, ctx: &GpuContext, cfg: &RansacConfig, cloud: &[Vec4]) -> Result<PlaneFit> {
        Ok(self.ransac_traced(ctx, cfg, cloud, false)?.0)
    }

    /// RANSAC with its trace; `with_trace` also reads back every hypothesis,
    /// count and cost (for the GPU-vs-CPU tests; three extra readbacks).
    pub fn ransac_traced(
        &self,
        ctx: &GpuContext,
        cfg: &RansacConfig,
        cloud: &[Vec4],
        with_trace: bool,
    ) -> Result<(PlaneFit, RansacTrace)> {
        let input = storage_init(ctx, "ransac cloud", cloud);
        let (compact, n) = self.compact_valid(ctx, &input, cloud.len() as u32)?;
        let mut trace = RansacTrace {
            n_points: n,
            best: [u32::MAX, 0, 0],
            ..Default::default()
        };
        if n < 3 || cfg.hypotheses == 0 {
            return Ok((PlaneFit::default(), trace));
        }
        let points = &compact.out_points;
        let params = soil::ransac_params(cfg, n as usize);
        let h = cfg.hypotheses as usize;
        let pbuf = uniform(ctx, "ransac params", &params);
        let hyps = storage(ctx, "ransac hypotheses", h as u64 * 48);
        let counts = storage(ctx, "ransac counts", h as u64 * 4);
        let costs = storage(ctx, "ransac costs", h as u64 * 4);
        let best = storage(ctx, "ransac best", 16);
        let plane = storage(ctx, "ransac plane", 48);
        let bg_h = self.hypotheses.kernel.bind_group(ctx, &[&pbuf, points, &hyps]);
        let bg_s = self
            .score
            .kernel
            .bind_group(ctx, &[&pbuf, points, &hyps, &counts, &costs, &best, &plane]);
        let mut enc = new_encoder(ctx);
        ctx.scoped("ransac", || -> Result<()> {
            self.hypotheses.dispatch(&mut enc, &bg_h, cfg.hypotheses)?;
            self.score
                .dispatch(&mut enc, &bg_s, params.scored_points(), cfg.hypotheses)
        })??;
        let b = submit_and_read::<u32>(ctx, enc, &best, 3)?;
        trace.best = [b[0], b[1], b[2]];
        if with_trace {
            trace.hypotheses = submit_and_read(ctx, new_encoder(ctx), &hyps, h)?;
            trace.counts = submit_and_read(ctx, new_encoder(ctx), &counts, h)?;
            trace.costs = submit_and_read(ctx, new_encoder(ctx), &costs, h)?;
        }
        if b[0] == u32::MAX {
            return Ok((PlaneFit::default(), trace));
        }
        let fit0 = PlaneFit {
            hypothesis: Some(b[0]),
            hypothesis_inliers: b[1],
            ..Default::default()
        };
        if !soil::has_consensus(cfg, b[1], params.scored_points()) {
            return Ok((fit0, trace));
        }
        // Refinement rounds: moments of the inliers on the GPU, the solve here.
        let fparams = uniform(
            ctx,
            "plane_fit params",
            &PlaneFitParams {
                n_points: n,
                ..Default::default()
            },
        );
        let n_partials = n.div_ceil(crate::gpu::context::WG_SIZE) as usize;
        let partials = storage(ctx, "plane_fit partials", n_partials as u64 * 48);
        let bg_f = self.fit.kernel.bind_group(ctx, &[&fparams, &plane, points, &partials]);
        // The winner, as `select_best` copied it (48 bytes).
        let start: Hypothesis = submit_and_read::<Hypothesis>(ctx, new_encoder(ctx), &plane, 1)?[0];
        let moments = |hyp: &Hypothesis| -> Result<MomentSums> {
            ctx.queue.write_buffer(&plane, 0, bytemuck::bytes_of(hyp));
            let mut enc = new_encoder(ctx);
            ctx.scoped("plane_fit", || self.fit.dispatch(&mut enc, &bg_f, n))??;
            let parts: Vec<Moments> = submit_and_read(ctx, enc, &partials, n_partials)?;
            Ok(MomentSums::from_partials(&parts, hyp.p0))
        };
        let refined = soil::refine(cfg, start, |h, _| moments(h))?;
        let (plane, inliers) = match refined {
            Some((p, c)) => (Some(p), c),
            None => (None, 0),
        };
        Ok((PlaneFit { plane, inliers, ..fit0 }, trace))
    }

    /// MHM: normals and group counts on the GPU, l_max and the solve on the host.
    /// Returns the fit and the GPU's (normals, samples, counts).
    #[allow(clippy::type_complexity)] // ok: a test-facing trace of three arrays
    pub fn mhm(
        &self,
        ctx: &GpuContext,
        cfg: &MhmConfig,
        width: u32,
        height: u32,
        cloud: &[Vec4],
    ) -> Result<(PlaneFit, (Vec<Vec4>, Vec<Vec4>, Vec<u32>))> {
        if width as usize * height as usize != cloud.len() || height < 2 {
            return soil::mhm_cpu(cfg, width, height, cloud).map(|f| (f, Default::default()));
        }
        let params = soil::mhm_params(cfg, width, height);
        let ns = params.n_samples();
        let input = storage_init(ctx, "mhm cloud", cloud);
        let pbuf = uniform(ctx, "mhm params", &params);
        let normals = storage(ctx, "mhm normals", ns as u64 * 16);
        let samples = storage(ctx, "mhm samples", ns as u64 * 16);
        let counts = storage(ctx, "mhm counts", ns as u64 * 4);
        let bg_n = self
            .normals
            .kernel
            .bind_group(ctx, &[&pbuf, &input, &normals, &samples]);
        let bg_g = self.group.kernel.bind_group(ctx, &[&pbuf, &normals, &samples, &counts]);
        let mut enc = new_encoder(ctx);
        ctx.scoped("mhm", || -> Result<()> {
            self.normals.dispatch(&mut enc, &bg_n, ns)?;
            self.group.dispatch(&mut enc, &bg_g, ns)
        })??;
        let c: Vec<u32> = submit_and_read(ctx, enc, &counts, ns as usize)?;
        let nr: Vec<Vec4> = submit_and_read(ctx, new_encoder(ctx), &normals, ns as usize)?;
        let sm: Vec<Vec4> = submit_and_read(ctx, new_encoder(ctx), &samples, ns as usize)?;
        let fit = soil::mhm_finish(cfg, &params, &nr, &sm, &c, cloud);
        Ok((fit, (nr, sm, c)))
    }
}

/// RANSAC on the GPU (compiles the kernels; see [`SoilKernels`] to reuse them).
pub fn ransac(ctx: &GpuContext, cfg: &RansacConfig, cloud: &[Vec4]) -> Result<PlaneFit> {
    SoilKernels::new(ctx)?.ransac(ctx, cfg, cloud)
}

/// MHM on the GPU.
pub fn mhm(ctx: &GpuContext, cfg: &MhmConfig, width: u32, height: u32, cloud: &[Vec4]) -> Result<PlaneFit> {
    Ok(SoilKernels::new(ctx)?.mhm(ctx, cfg, width, height, cloud)?.0)
}
