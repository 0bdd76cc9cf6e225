//! The GPU backend's whole frame (thesis Figure 3.14) as one command
//! encoder, one queue submission and one readback, with either plane finder.
//!
//! Stages as recorded: depth_to_points → the soil plane, by RANSAC
//! (plane_filter → ransac_hypotheses → ransac_score → plane_solve:
//! consensus, `refine_rounds` × [plane_fit → solve], the final count) or by
//! MHM ([`mhm`]: mhm_normals → mhm_group → mhm_select → plane_solve, the
//! same refinement on a subsample) → residual → cluster_select + cluster →
//! cp_filter → spear_model. Counts only the GPU knows reach later kernels as
//! copies into their uniforms and as indirect-dispatch arguments; the frame
//! maps one staging buffer: a [`FrameReadback`] header, the kept clusters
//! and the spear models. With frames in flight each frame has its own
//! buffers (a `FrameSlot`): `submit` records and submits frame N+1 while
//! frame N computes, `collect` maps the oldest. `docs/stages.md` walks
//! through it;
//! `tests/gpu_frame.rs` counts submissions and readbacks and compares with
//! the CPU frame.
//!
//! Over 600 lines, kept whole on purpose: the buffers, their bind groups and
//! the recorded copies and dispatches are one contract (which copy patches
//! which uniform at which offset, which buffer carries which dispatch
//! arguments), and it reads in one place.

use std::collections::VecDeque;
use std::sync::Arc;

use glam::Vec2;

use std::mem::{offset_of, size_of};

mod mhm;

use super::{FrameOutput, PerceiveConfig};
use crate::calib::CameraCalibration;
use crate::cloud::CloudConfig;
use crate::error::{Error, Result};
use crate::frame::DepthFrame;
use crate::gpu::context::{GpuContext, PendingRead, MAX_GROUPS_PER_DIM, WG_SIZE};
use crate::gpu::kernel::{groups_1d, storage, storage_indirect, uniform};
use crate::gpu::{
    cluster, cluster_select, cp_filter, depth_to_points, plane_filter, plane_solve, residual, spear_model,
};
use crate::layout::{
    ClusterInfo, ClusterParams, ClusterSelectParams, CompactTotal, CpFilterParams, FrameReadback, Hypothesis, Moments,
    PlaneFilterParams, PlaneFitParams, PlaneSolveParams, PlaneState, RansacParams, ResidualParams, SpearModelParams,
    SpearOut,
};
use crate::mask::{truth_label_keep, BoxMask};
use crate::soil::{self, PlaneMethod};
use crate::spear::{SpearObservation, Widths};

/// Clusters a frame may keep by default (the readback holds this many models).
pub const DEFAULT_MAX_CLUSTERS: u32 = 256;
/// Detector boxes a frame may carry.
pub const MAX_BOXES: u32 = 1024;
/// Frames a pipeline may hold in flight (each with its own buffers).
pub const MAX_FRAMES_IN_FLIGHT: usize = 4;

/// Where the readback's parts lie (bytes): the header's fields, then the clusters.
const OFF_VALID: u64 = offset_of!(FrameReadback, valid) as u64;
const OFF_STATE: u64 = offset_of!(FrameReadback, state) as u64;
const OFF_REST: u64 = offset_of!(FrameReadback, residual) as u64;
const OFF_INFO: u64 = offset_of!(FrameReadback, info) as u64;
const OFF_CLUSTERS: u64 = size_of::<FrameReadback>() as u64;
/// Bytes of a compaction's total, of the counters, and of one field of each.
const TOTAL: u64 = size_of::<CompactTotal>() as u64;
const INFO: u64 = size_of::<ClusterInfo>() as u64;
const ARGS: u64 = offset_of!(CompactTotal, args) as u64;
const WORD: u64 = 4;
/// Timestamps: the frame's start and the end of each of its five stages.
const STAMPS: u32 = 6;

struct Kernels {
    cloud: depth_to_points::DepthToPoints,
    soil: soil::gpu::SoilKernels,
    solve: plane_solve::PlaneSolve,
    residual: residual::Residual,
    cluster: cluster::Cluster,
    select: cluster_select::ClusterSelect,
    cp: cp_filter::CpFilter,
    model: spear_model::SpearModel,
}

struct Buffers {
    cloud: depth_to_points::DepthToPointsBuffers,
    valid: plane_filter::PlaneFilterBuffers,
    ransac_params: wgpu::Buffer,
    fit_params: wgpu::Buffer,
    solve_params: wgpu::Buffer,
    counts: wgpu::Buffer,
    costs: wgpu::Buffer,
    state: wgpu::Buffer,
    score_args: wgpu::Buffer,
    residual_params: wgpu::Buffer,
    rgb_of: wgpu::Buffer,
    boxes: wgpu::Buffer,
    bits: wgpu::Buffer,
    rest_total: wgpu::Buffer,
    cluster_params: wgpu::Buffer,
    keys: wgpu::Buffer,
    slots: wgpu::Buffer,
    stats: wgpu::Buffer,
    select_params: wgpu::Buffer,
    clusters: wgpu::Buffer,
    info: wgpu::Buffer,
    cp_params: wgpu::Buffer,
    model_params: wgpu::Buffer,
    spears: wgpu::Buffer,
    staging: wgpu::Buffer,
    /// Stage boundaries (where the adapter has timestamp queries).
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer)>,
    bg_hyp: wgpu::BindGroup,
    bg_score: wgpu::BindGroup,
    bg_fit: wgpu::BindGroup,
    bg_solve: wgpu::BindGroup,
    bg_residual: wgpu::BindGroup,
    bg_cluster: wgpu::BindGroup,
    bg_select: wgpu::BindGroup,
    bg_cp: wgpu::BindGroup,
    bg_model: wgpu::BindGroup,
    /// The soil plane by MHM (`soil.method = "mhm"`), recorded in place of RANSAC's.
    mhm: Option<mhm::MhmFrame>,
}

/// One frame's buffers, and its readback while the frame is in flight.
struct FrameSlot {
    b: Buffers,
    /// The depth → RGB table this slot's `rgb_of` holds.
    rgb_table: Vec<Vec2>,
    pending: Option<PendingRead>,
}

/// The GPU frame pipeline for one camera.
pub struct GpuFramePipeline {
    pub cfg: PerceiveConfig,
    ctx: Arc<GpuContext>,
    width: u32,
    height: u32,
    max_clusters: u32,
    k: Kernels,
    /// One set of buffers per frame in flight, used in turn.
    frames: Vec<FrameSlot>,
    /// The slot the next frame goes into, and the slots in flight, oldest first.
    next: usize,
    in_flight: VecDeque<usize>,
    residual: ResidualParams,
    bits: Vec<u32>,
    /// The readback's words and the clusters' order, reused frame after frame.
    words: Vec<u32>,
    order: Vec<usize>,
    out: FrameOutput,
}

/// Copy `len` bytes of `src` at `from` into `dst` at `to` (inside the encoder).
fn patch(enc: &mut wgpu::CommandEncoder, src: &wgpu::Buffer, from: u64, dst: &wgpu::Buffer, to: u64, len: u64) {
    enc.copy_buffer_to_buffer(src, from, dst, to, len);
}

impl Buffers {
    /// Write timestamp `i` (a stage boundary) when the adapter has them.
    fn stamp(&self, enc: &mut wgpu::CommandEncoder, i: u32) {
        if let Some((qs, _)) = &self.timestamps {
            enc.write_timestamp(qs, i);
        }
    }
}

impl GpuFramePipeline {
    /// Compile every kernel and allocate every buffer for `calib`'s frames;
    /// `max_clusters` bounds the clusters a frame keeps (0: the default,
    /// [`DEFAULT_MAX_CLUSTERS`]; a frame with more is an error naming both
    /// numbers). One frame at a time: [`GpuFramePipeline::run`].
    pub fn new(
        ctx: Arc<GpuContext>,
        calib: &CameraCalibration,
        cloud_cfg: &CloudConfig,
        cfg: PerceiveConfig,
        max_clusters: u32,
    ) -> Result<Self> {
        Self::with_frames_in_flight(ctx, calib, cloud_cfg, cfg, max_clusters, 1)
    }

    /// [`GpuFramePipeline::new`] with buffers for `frames_in_flight` frames
    /// (1 to [`MAX_FRAMES_IN_FLIGHT`]): [`GpuFramePipeline::submit`] records and
    /// submits a frame while earlier ones still compute, and
    /// [`GpuFramePipeline::collect`] reads the oldest back.
    pub fn with_frames_in_flight(
        ctx: Arc<GpuContext>,
        calib: &CameraCalibration,
        cloud_cfg: &CloudConfig,
        cfg: PerceiveConfig,
        max_clusters: u32,
        frames_in_flight: usize,
    ) -> Result<Self> {
        if !(1..=MAX_FRAMES_IN_FLIGHT).contains(&frames_in_flight) {
            return Err(Error::Config(format!(
                "{frames_in_flight} GPU frames in flight: 1 to {MAX_FRAMES_IN_FLIGHT}"
            )));
        }
        calib.validate().map_err(Error::Config)?;
        cloud_cfg.validate()?;
        if cfg.soil.method == PlaneMethod::Mhm {
            mhm::MhmFrame::check(&cfg.soil.mhm, calib.width, calib.height)?;
        }
        if !(cfg.cluster.tolerance > 0.0) {
            return Err(Error::Config(format!(
                "cluster tolerance {} must be positive",
                cfg.cluster.tolerance
            )));
        }
        let max_clusters = match max_clusters {
            0 => DEFAULT_MAX_CLUSTERS,
            m => m.min(MAX_GROUPS_PER_DIM),
        };
        let (w, h) = (calib.width, calib.height);
        let n = w * h;
        let ctx2 = ctx.clone();
        let c = &*ctx2;
        let k = Kernels {
            cloud: depth_to_points::DepthToPoints::new(c)?,
            soil: soil::gpu::SoilKernels::new(c)?,
            solve: plane_solve::PlaneSolve::new(c)?,
            residual: residual::Residual::new(c)?,
            cluster: cluster::Cluster::new(c)?,
            select: cluster_select::ClusterSelect::new(c)?,
            cp: cp_filter::CpFilter::new(c)?,
            model: spear_model::SpearModel::new(c)?,
        };
        let rays = calib.ray_table();
        let cloud_params = cloud_cfg.params(&rays);
        let rc = &cfg.soil.ransac;
        let hyps = rc.hypotheses.max(1);
        let cp_bands = cfg.cp_filter.bands.clamp(1, 256) as u32;
        let residual_p = ResidualParams {
            below: cfg.soil.band_below,
            above: cfg.soil.band_above,
            n_points: n,
            ..Default::default()
        }
        .with_camera(calib);
        let mut frames = Vec::with_capacity(frames_in_flight);
        for _ in 0..frames_in_flight {
            let cloud = k.cloud.buffers(c, w, h)?;
            cloud.write_rays(c, &rays)?;
            cloud.write_params(c, &cloud_params)?;
            let b = c.scoped("allocating the GPU frame pipeline", || -> Result<Buffers> {
                let valid = k.soil.filter.buffers(
                    c,
                    &PlaneFilterParams {
                        mode: 0,
                        n_points: n,
                        ..Default::default()
                    },
                    &cloud.points,
                );
                let ransac_params = uniform(c, "frame ransac params", &soil::ransac_params(rc, 0));
                let fit_params = uniform(c, "frame plane_fit params", &PlaneFitParams::default());
                let solve_params = uniform(
                    c,
                    "frame plane_solve params",
                    &PlaneSolveParams {
                        n_samples: rc.sample_points,
                        n_hypotheses: hyps,
                        threshold: rc.threshold,
                        min_inlier_fraction: rc.min_inlier_fraction,
                        ..Default::default()
                    },
                );
                let hyp = storage(c, "frame hypotheses", hyps as u64 * 48);
                let counts = storage(c, "frame counts", hyps as u64 * 4);
                let costs = storage(c, "frame costs", hyps as u64 * 4);
                let best = storage(c, "frame best", 16);
                let plane = storage(c, "frame plane", size_of::<Hypothesis>() as u64);
                let partials = storage(
                    c,
                    "frame partials",
                    n.div_ceil(WG_SIZE) as u64 * size_of::<Moments>() as u64,
                );
                let state = storage(c, "frame plane state", size_of::<PlaneState>() as u64);
                let score_args = storage_indirect(c, "frame score args", TOTAL);
                let residual_params = uniform(c, "frame residual params", &residual_p);
                let rgb_of = storage(c, "frame rgb_of", n as u64 * 8);
                let boxes = storage(c, "frame boxes", MAX_BOXES as u64 * 16);
                let bits = storage(c, "frame bits", n.div_ceil(32) as u64 * 4);
                let rest = storage(c, "frame residual points", n as u64 * 16);
                let rest_groups = storage(c, "frame residual groups", n.div_ceil(256) as u64 * 4);
                let rest_total = storage_indirect(c, "frame residual total", TOTAL);
                let table = (2 * n).max(1024).next_power_of_two();
                let cluster_params = uniform(
                    c,
                    "frame cluster params",
                    &ClusterParams {
                        table_size: table,
                        r2: cfg.cluster.tolerance * cfg.cluster.tolerance,
                        inv_edge: 1.0 / (cfg.cluster.tolerance * crate::cpu::cluster::VOXEL_FRACTION),
                        ..Default::default()
                    },
                );
                let keys = storage(c, "frame cluster keys", table as u64 * 4);
                let slots = storage(c, "frame cluster slots", 4 * table as u64 * 4);
                let aux = storage(c, "frame cluster aux", 2 * n as u64 * 4);
                let uf = storage(c, "frame cluster uf", 2 * n as u64 * 4);
                let stats = storage(c, "frame cluster stats", 16);
                let select_params = uniform(
                    c,
                    "frame select params",
                    &ClusterSelectParams {
                        n_points: 0,
                        min_size: cfg.cluster.min_size.min(u32::MAX as usize) as u32,
                        max_size: cfg.cluster.max_size.min(u32::MAX as usize) as u32,
                        max_clusters,
                        table_capacity: table,
                        ..Default::default()
                    },
                );
                let select_groups = storage(c, "frame select groups", n.div_ceil(256) as u64 * 4);
                let clusters = storage(c, "frame clusters", max_clusters as u64 * 8);
                let labels = storage(c, "frame labels", n as u64 * 4);
                let keep = storage(c, "frame keep", n as u64 * 4);
                let info = storage_indirect(c, "frame cluster info", INFO);
                let cp_params = uniform(c, "frame cp params", &cfg.cp_filter.params([0.0; 4], 0, 0));
                let extent = storage(c, "frame cp extent", 2 * max_clusters as u64 * 4);
                let pilots = storage(
                    c,
                    "frame cp pilots",
                    (cp_filter::PILOT_WORDS as u64) * max_clusters as u64 * cp_bands as u64 * 4,
                );
                let model_params = uniform(c, "frame model params", &cfg.model.params([0.0; 4], 0, 0));
                let spear_bytes = max_clusters as u64 * size_of::<SpearOut>() as u64;
                let spears = storage(c, "frame spears", spear_bytes);
                let staging = c.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("frame readback"),
                    size: OFF_CLUSTERS + max_clusters as u64 * 8 + spear_bytes + STAMPS as u64 * 8,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                let timestamps = c.timestamps.then(|| {
                    let qs = c.device.create_query_set(&wgpu::QuerySetDescriptor {
                        label: Some("frame stage timestamps"),
                        ty: wgpu::QueryType::Timestamp,
                        count: STAMPS,
                    });
                    let resolve = c.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("frame timestamps"),
                        size: STAMPS as u64 * 8,
                        usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                        mapped_at_creation: false,
                    });
                    (qs, resolve)
                });
                let pts = &valid.out_points;
                let bg_hyp = k.soil.hypotheses.kernel.bind_group(c, &[&ransac_params, pts, &hyp]);
                let bg_score = k
                    .soil
                    .score
                    .kernel
                    .bind_group(c, &[&ransac_params, pts, &hyp, &counts, &costs, &best, &plane]);
                let bg_fit = k.soil.fit.kernel.bind_group(c, &[&fit_params, &plane, pts, &partials]);
                let bg_solve = k
                    .solve
                    .kernel
                    .bind_group(c, &[&solve_params, &best, &partials, &plane, &state, &score_args]);
                let bg_residual = k.residual.kernel.bind_group(
                    c,
                    &[
                        &residual_params,
                        &cloud.points,
                        &rgb_of,
                        &boxes,
                        &bits,
                        &rest,
                        &rest_groups,
                        &rest_total,
                    ],
                );
                let bg_cluster = k
                    .cluster
                    .kernel
                    .bind_group(c, &[&cluster_params, &rest, &keys, &slots, &aux, &uf, &stats]);
                let bg_select = k.select.kernel.bind_group(
                    c,
                    &[
                        &select_params,
                        &rest,
                        &uf,
                        &select_groups,
                        &clusters,
                        &labels,
                        &keep,
                        &info,
                    ],
                );
                let bg_cp =
                    k.cp.kernel
                        .bind_group(c, &[&cp_params, &rest, &labels, &extent, &pilots, &keep]);
                let bg_model = k.model.kernel.bind_group(c, &[&model_params, &rest, &labels, &spears]);
                let mhm = match cfg.soil.method {
                    PlaneMethod::Ransac => None,
                    PlaneMethod::Mhm => Some(mhm::MhmFrame::new(
                        c,
                        &k.soil,
                        &k.solve,
                        &cfg.soil.mhm,
                        (w, h),
                        mhm::Shared {
                            points: &cloud.points,
                            partials: &partials,
                            plane: &plane,
                            state: &state,
                            args: &score_args,
                        },
                    )?),
                };
                Ok(Buffers {
                    cloud,
                    valid,
                    ransac_params,
                    fit_params,
                    solve_params,
                    counts,
                    costs,
                    state,
                    score_args,
                    residual_params,
                    rgb_of,
                    boxes,
                    bits,
                    rest_total,
                    cluster_params,
                    keys,
                    slots,
                    stats,
                    select_params,
                    clusters,
                    info,
                    cp_params,
                    model_params,
                    spears,
                    staging,
                    timestamps,
                    bg_hyp,
                    bg_score,
                    bg_fit,
                    bg_solve,
                    bg_residual,
                    bg_cluster,
                    bg_select,
                    bg_cp,
                    bg_model,
                    mhm,
                })
            })??;
            frames.push(FrameSlot {
                b,
                rgb_table: Vec::new(),
                pending: None,
            });
        }
        Ok(GpuFramePipeline {
            cfg,
            ctx,
            width: w,
            height: h,
            max_clusters,
            k,
            frames,
            next: 0,
            in_flight: VecDeque::with_capacity(frames_in_flight),
            residual: residual_p,
            bits: Vec::with_capacity(n.div_ceil(32) as usize),
            words: Vec::new(),
            order: Vec::with_capacity(max_clusters as usize),
            out: FrameOutput {
                spears: Vec::with_capacity(max_clusters as usize),
                ..Default::default()
            },
        })
    }

    /// The adapter this pipeline runs on.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Upload the frame's mask into slot `s` and set its residual uniform's mask fields.
    fn write_mask(&mut self, s: usize, mask: &BoxMask) -> Result<()> {
        let n = (self.width * self.height) as usize;
        let ctx = &*self.ctx;
        let slot = &mut self.frames[s];
        mask.check(n)?;
        let (mode, n_boxes, margin) = match mask {
            BoxMask::None => (0, 0, 0.0),
            BoxMask::Labels { labels, spears } => {
                let keep = truth_label_keep(labels, spears, self.width as usize, self.height as usize);
                crate::cpu::residual::pack_bits(keep, &mut self.bits);
                ctx.queue
                    .write_buffer(&slot.b.bits, 0, bytemuck::cast_slice(&self.bits));
                (2, 0, 0.0)
            }
            BoxMask::Boxes {
                boxes,
                rgb_of,
                margin,
                shift,
            } => {
                if boxes.len() > MAX_BOXES as usize {
                    return Err(Error::Frame(format!(
                        "{} detector boxes; the GPU frame takes at most {MAX_BOXES}",
                        boxes.len()
                    )));
                }
                // The table changes with the homography only: upload it when it differs.
                if slot.rgb_table.as_slice() != &rgb_of[..n] {
                    slot.rgb_table.clear();
                    slot.rgb_table.extend_from_slice(&rgb_of[..n]);
                    ctx.queue
                        .write_buffer(&slot.b.rgb_of, 0, bytemuck::cast_slice(&slot.rgb_table));
                }
                if !boxes.is_empty() {
                    ctx.queue.write_buffer(&slot.b.boxes, 0, bytemuck::cast_slice(boxes));
                }
                self.residual.set_shift(*shift);
                (1, boxes.len() as u32, *margin)
            }
        };
        self.residual.mask = mode;
        self.residual.n_boxes = n_boxes;
        self.residual.margin = margin;
        ctx.queue
            .write_buffer(&slot.b.residual_params, 0, bytemuck::bytes_of(&self.residual));
        Ok(())
    }

    /// Record the whole frame into one encoder, on slot `s`'s buffers.
    fn record(&self, s: usize) -> Result<wgpu::CommandEncoder> {
        let (k, b) = (&self.k, &self.frames[s].b);
        let ctx = &*self.ctx;
        let n = self.width * self.height;
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        let e = &mut enc;
        // Section 3.2: depth → organised cloud.
        b.stamp(e, 0);
        k.cloud.dispatch(e, &b.cloud)?;
        b.stamp(e, 1);
        // Section 3.3.4 (MHM) or 3.3.5 (RANSAC): the soil plane into `state`.
        match &b.mhm {
            Some(m) => m.record(e, &k.soil, &k.solve)?,
            None => self.record_ransac(e, b)?,
        }
        // The plane into the three uniforms that start with it.
        let plane = (offset_of!(PlaneState, plane) as u64, size_of::<[f32; 4]>() as u64);
        for (dst, at) in [
            (&b.residual_params, offset_of!(ResidualParams, plane)),
            (&b.cp_params, offset_of!(CpFilterParams, plane)),
            (&b.model_params, offset_of!(SpearModelParams, plane)),
        ] {
            patch(e, &b.state, plane.0, dst, at as u64, plane.1);
        }
        b.stamp(e, 2);
        // Sections 3.3-3.4: soil band, below the soil and outside the boxes, in one pass.
        k.residual.dispatch(e, &b.bg_residual, n)?;
        b.stamp(e, 3);
        for (dst, at) in [
            (&b.cluster_params, offset_of!(ClusterParams, n_points)),
            (&b.select_params, offset_of!(ClusterSelectParams, n_points)),
            (&b.cp_params, offset_of!(CpFilterParams, n_points)),
            (&b.model_params, offset_of!(SpearModelParams, n_points)),
        ] {
            patch(e, &b.rest_total, 0, dst, at as u64, WORD);
        }
        // Section 3.6: Euclidean clusters.
        let sel = &k.select.kernel;
        let rest_grid = (&b.rest_total, ARGS);
        sel.dispatch(e, "reset", &b.bg_select, (1, 1, 1))?;
        sel.dispatch_indirect(e, "bounds", &b.bg_select, rest_grid.0, rest_grid.1)?;
        sel.dispatch(e, "origin", &b.bg_select, (1, 1, 1))?;
        let origin = offset_of!(ClusterInfo, origin) as u64;
        patch(
            e,
            &b.info,
            origin,
            &b.cluster_params,
            offset_of!(ClusterParams, origin) as u64,
            3 * WORD,
        );
        let slots = offset_of!(ClusterInfo, table_slots) as u64;
        patch(
            e,
            &b.info,
            slots,
            &b.cluster_params,
            offset_of!(ClusterParams, table_size) as u64,
            WORD,
        );
        e.clear_buffer(&b.keys, 0, None);
        e.clear_buffer(&b.slots, 0, None);
        e.clear_buffer(&b.stats, 0, None);
        let cl = &k.cluster.kernel;
        cl.dispatch_indirect(e, "init", &b.bg_cluster, rest_grid.0, rest_grid.1)?;
        cl.dispatch_indirect(e, "insert", &b.bg_cluster, rest_grid.0, rest_grid.1)?;
        cl.dispatch(e, "scan", &b.bg_cluster, (1, 1, 1))?;
        cl.dispatch_indirect(e, "scatter", &b.bg_cluster, rest_grid.0, rest_grid.1)?;
        patch(
            e,
            &b.stats,
            0,
            &b.info,
            offset_of!(ClusterInfo, largest_voxel) as u64,
            2 * WORD,
        );
        sel.dispatch(e, "link_args", &b.bg_select, (1, 1, 1))?;
        cl.dispatch_indirect(
            e,
            "link",
            &b.bg_cluster,
            &b.info,
            offset_of!(ClusterInfo, link_args) as u64,
        )?;
        cl.dispatch_indirect(e, "compress", &b.bg_cluster, rest_grid.0, rest_grid.1)?;
        sel.dispatch_indirect(e, "count", &b.bg_select, rest_grid.0, rest_grid.1)?;
        sel.dispatch(e, "scan", &b.bg_select, (1, 1, 1))?;
        sel.dispatch_indirect(e, "assign", &b.bg_select, rest_grid.0, rest_grid.1)?;
        sel.dispatch_indirect(e, "relabel", &b.bg_select, rest_grid.0, rest_grid.1)?;
        b.stamp(e, 4);
        let kept = offset_of!(ClusterInfo, kept) as u64;
        patch(
            e,
            &b.info,
            kept,
            &b.cp_params,
            offset_of!(CpFilterParams, n_clusters) as u64,
            WORD,
        );
        patch(
            e,
            &b.info,
            kept,
            &b.model_params,
            offset_of!(SpearModelParams, n_clusters) as u64,
            WORD,
        );
        // Section 3.5.3: the CP filter.
        if !self.cfg.no_cp_filter {
            let cp = &k.cp.kernel;
            let bands = self.cfg.cp_filter.bands.clamp(1, 256) as u32;
            cp.dispatch(
                e,
                "reset",
                &b.bg_cp,
                groups_1d(cp_filter::PILOT_WORDS as u32 * self.max_clusters * bands),
            )?;
            for entry in cp_filter::passes(self.cfg.cp_filter.shift_steps) {
                cp.dispatch_indirect(e, entry, &b.bg_cp, rest_grid.0, rest_grid.1)?;
            }
            sel.dispatch_indirect(e, "drop_flying", &b.bg_select, rest_grid.0, rest_grid.1)?;
        }
        // Section 3.6.1: a spear model per cluster.
        let model_args = offset_of!(ClusterInfo, model_args) as u64;
        k.model
            .kernel
            .dispatch_indirect(e, "main", &b.bg_model, &b.info, model_args)?;
        b.stamp(e, 5);
        if let Some((qs, resolve)) = &b.timestamps {
            e.resolve_query_set(qs, 0..STAMPS, resolve, 0);
            let at = b.staging.size() - STAMPS as u64 * 8;
            patch(e, resolve, 0, &b.staging, at, STAMPS as u64 * 8);
        }
        // The frame's one readback.
        patch(e, &b.valid.total, 0, &b.staging, OFF_VALID, TOTAL);
        patch(e, &b.state, 0, &b.staging, OFF_STATE, size_of::<PlaneState>() as u64);
        patch(e, &b.rest_total, 0, &b.staging, OFF_REST, TOTAL);
        patch(e, &b.info, 0, &b.staging, OFF_INFO, INFO);
        let cb = self.max_clusters as u64 * 8;
        patch(e, &b.clusters, 0, &b.staging, OFF_CLUSTERS, cb);
        patch(
            e,
            &b.spears,
            0,
            &b.staging,
            OFF_CLUSTERS + cb,
            self.max_clusters as u64 * size_of::<SpearOut>() as u64,
        );
        Ok(enc)
    }

    /// RANSAC on the valid points, refined, all on the GPU (section 3.3.5).
    fn record_ransac(&self, e: &mut wgpu::CommandEncoder, b: &Buffers) -> Result<()> {
        let k = &self.k;
        let rc = &self.cfg.soil.ransac;
        k.soil.filter.dispatch(e, &b.valid)?;
        // The valid count into each n_points (the first field of all three uniforms).
        const _: () = assert!(offset_of!(RansacParams, n_points) == 0 && offset_of!(PlaneFitParams, n_points) == 0);
        const _: () = assert!(offset_of!(PlaneSolveParams, n_points) == 0);
        for dst in [&b.ransac_params, &b.fit_params, &b.solve_params] {
            patch(e, &b.valid.total, 0, dst, 0, WORD);
        }
        k.solve.kernel.dispatch(e, "args_main", &b.bg_solve, (1, 1, 1))?;
        k.soil.hypotheses.dispatch(e, &b.bg_hyp, rc.hypotheses.max(1))?;
        e.clear_buffer(&b.counts, 0, None);
        e.clear_buffer(&b.costs, 0, None);
        k.soil
            .score
            .kernel
            .dispatch_indirect(e, "score", &b.bg_score, &b.score_args, 0)?;
        k.soil.score.kernel.dispatch(e, "select_best", &b.bg_score, (1, 1, 1))?;
        k.solve.kernel.dispatch(e, "start", &b.bg_solve, (1, 1, 1))?;
        for _ in 0..rc.refine_rounds.max(1) {
            k.soil
                .fit
                .kernel
                .dispatch_indirect(e, "main", &b.bg_fit, &b.valid.total, ARGS)?;
            k.solve.kernel.dispatch(e, "solve", &b.bg_solve, (1, 1, 1))?;
        }
        k.soil
            .fit
            .kernel
            .dispatch_indirect(e, "main", &b.bg_fit, &b.valid.total, ARGS)?;
        k.solve.kernel.dispatch(e, "finish", &b.bg_solve, (1, 1, 1))?;
        Ok(())
    }

    /// What the last frame gave.
    pub fn output(&self) -> &FrameOutput {
        &self.out
    }

    /// One frame: upload, one submission, one readback (after the frames
    /// still in flight, whose outputs are dropped).
    pub fn run(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<&FrameOutput> {
        while !self.in_flight.is_empty() {
            let _ = self.collect();
        }
        self.submit(depth, mask)?;
        match self.collect()? {
            Some(out) => Ok(out),
            None => Err(Error::Gpu("the submitted frame is not in flight".into())),
        }
    }

    /// Frames submitted and not yet collected.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Upload a frame and submit it (one submission) without waiting for
    /// it; an error when every slot is in flight ([`GpuFramePipeline::collect`]
    /// one first). A bad frame or mask is an error and nothing is submitted.
    pub fn submit(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<()> {
        if self.in_flight.len() == self.frames.len() {
            return Err(Error::Frame(format!(
                "{} GPU frames are in flight: collect one before submitting another",
                self.frames.len()
            )));
        }
        let s = self.next;
        if (depth.width, depth.height) != (self.width, self.height) || depth.data.len() != self.frames[s].b.cloud.len()
        {
            return Err(Error::Frame(format!(
                "depth frame is {}x{} ({} samples) but the calibration is for {}x{}",
                depth.width,
                depth.height,
                depth.data.len(),
                self.width,
                self.height
            )));
        }
        self.write_mask(s, mask)?;
        self.frames[s].b.cloud.write_depth(&self.ctx, &depth.data)?;
        let ctx = self.ctx.clone();
        let enc = ctx.scoped("recording the frame", || self.record(s))??;
        let index = ctx.scoped("submitting the frame", || ctx.submit(enc.finish()))?;
        let staging = &self.frames[s].b.staging;
        self.frames[s].pending = Some(ctx.map_pending(staging, staging.size(), Some(index)));
        self.in_flight.push_back(s);
        self.next = (s + 1) % self.frames.len();
        Ok(())
    }

    /// Wait for the oldest frame in flight and decode its readback (`None`
    /// when no frame is in flight).
    pub fn collect(&mut self) -> Result<Option<&FrameOutput>> {
        let Some(s) = self.in_flight.pop_front() else {
            return Ok(None);
        };
        let pending = self.frames[s]
            .pending
            .take()
            .ok_or_else(|| Error::Gpu("a frame in flight without its readback".into()))?;
        let ctx = self.ctx.clone();
        let mut words = std::mem::take(&mut self.words);
        let read = ctx.read_pending(pending, &self.frames[s].b.staging, &mut words);
        let decoded = read.and_then(|()| self.decode(&words));
        self.words = words;
        decoded?;
        let words = &self.words;
        self.out.ms = Default::default();
        if self.frames[s].b.timestamps.is_some() {
            let n = words.len();
            let stamps = &words[n - 2 * STAMPS as usize..];
            let at = |i: usize| stamps[2 * i] as u64 | (stamps[2 * i + 1] as u64) << 32;
            let period_ms = ctx.queue.get_timestamp_period() as f64 * 1e-6;
            let ms = |i: usize| at(i + 1).saturating_sub(at(i)) as f64 * period_ms;
            let m = &mut self.out.ms;
            (m.cloud, m.plane, m.residual, m.cluster, m.models) = (ms(0), ms(1), ms(2), ms(3), ms(4));
        }
        Ok(Some(&self.out))
    }

    fn decode(&mut self, words: &[u32]) -> Result<()> {
        let at = |off: u64| (off / 4) as usize;
        let head: FrameReadback = bytemuck::pod_read_unaligned(bytemuck::cast_slice(&words[..at(OFF_CLUSTERS)]));
        let (state, info) = (head.state, head.info);
        self.out.spears.clear();
        self.out.plane = (state.has_plane != 0).then(|| state.plane.map(|v| v as f64));
        self.out.residual = head.residual.count as usize;
        self.out.clusters = info.clusters as usize;
        if info.out_of_grid > 0 {
            return Err(Error::Frame(format!(
                "{} residual points lie outside the GPU voxel grid ({} voxels of κr·{} = {} m; κr = {} m)",
                info.out_of_grid,
                cluster::GRID,
                crate::cpu::cluster::VOXEL_FRACTION,
                self.cfg.cluster.tolerance * crate::cpu::cluster::VOXEL_FRACTION,
                self.cfg.cluster.tolerance
            )));
        }
        if info.clusters > self.max_clusters {
            return Err(Error::Frame(format!(
                "{} clusters in one frame; the GPU frame keeps at most {} (raise [engine] gpu_max_clusters)",
                info.clusters, self.max_clusters
            )));
        }
        let kept = (info.kept as usize).min(self.max_clusters as usize);
        let table = &words[at(OFF_CLUSTERS)..at(OFF_CLUSTERS) + 2 * kept];
        let spear_words = size_of::<SpearOut>() / 4;
        let s0 = at(OFF_CLUSTERS) + 2 * self.max_clusters as usize;
        // The CPU backend's order: largest cluster first, ties by smallest root.
        let mut order = std::mem::take(&mut self.order);
        order.clear();
        order.extend(0..kept);
        order.sort_unstable_by_key(|&i| (std::cmp::Reverse(table[2 * i + 1]), table[2 * i]));
        for (rank, &i) in order.iter().enumerate() {
            let s: SpearOut = bytemuck::pod_read_unaligned(bytemuck::cast_slice(
                &words[s0 + i * spear_words..s0 + (i + 1) * spear_words],
            ));
            if s.valid == 0 {
                continue;
            }
            let nw = (s.n_widths as usize).min(16);
            let widths: [f64; 16] = s.widths.map(|v| v as f64);
            self.out.spears.push(SpearObservation {
                base: [s.base[0] as f64, s.base[1] as f64, s.base[2] as f64],
                top: [s.top[0] as f64, s.top[1] as f64, s.top[2] as f64],
                length: s.length as f64,
                z_height: s.z_height as f64,
                widths: Widths::from_slice(&widths[..nw]),
                n_points: s.n_points as usize,
                cluster_id: rank,
                bottom: s.bottom as f64,
            });
        }
        self.order = order;
        crate::spear::stack_fragments(&self.cfg.model, &mut self.out.spears);
        Ok(())
    }
}
