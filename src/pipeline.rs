//! The per-frame pipeline (thesis Figure 3.14), one stage per line.
//!
//! [`FramePipeline`] is the CPU backend's whole frame: depth → organised
//! cloud → soil plane → soil band, points below it and points outside the
//! CNN's boxes removed in one pass → Euclidean clusters → CP filter → spear
//! models. Every buffer is allocated when the pipeline is built, for the
//! camera's frame size, and reused: in the steady state a frame allocates
//! nothing (`tests/alloc.rs` counts). Its results are the stage-by-stage
//! reference's ([`crate::spear::observe`]) exactly (`tests/pipeline.rs`).
//!
//! The GPU backend's whole frame is [`crate::gpu::frame::GpuFramePipeline`]:
//! the same stages recorded into one submission with one readback
//! (`tests/gpu_frame.rs` counts them and compares the two backends).

use std::sync::Arc;

use crate::calib::{CameraCalibration, RayTable};
use crate::config::{CloudConfig, GpuConfig};
use crate::cpu;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::gpu::{self, GpuContext, GpuOptions};
use crate::layout::DepthToPointsParams;
use crate::layout::PlaneFilterParams;
use crate::soil::{PlaneMethod, RansacWork};
use crate::spear::{SpearObservation, SpearPipelineConfig, SpearScratch};

/// Which backend the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// A hardware GPU when one exists, else the CPU.
    Auto,
    Cpu,
    /// Any GPU adapter, software (lavapipe) included.
    Gpu,
}

/// Where the heavy stages run.
#[derive(Clone, Debug)]
pub enum Backend {
    Cpu,
    Gpu(Arc<GpuContext>),
}

impl Backend {
    /// Resolve a choice: `Auto` takes a hardware adapter or falls back to the
    /// CPU (a software adapter is slower than the CPU backend); `Gpu` takes
    /// any adapter and is an error when there is none.
    pub fn select(choice: BackendChoice, cfg: &GpuConfig) -> Result<Backend> {
        let forced = std::env::var("ASPARAGUS_ADAPTER").is_ok_and(|s| !s.is_empty());
        match choice {
            BackendChoice::Cpu => Ok(Backend::Cpu),
            BackendChoice::Gpu => Ok(Backend::Gpu(Arc::new(GpuContext::new(&GpuOptions {
                adapter: cfg.adapter.clone(),
                allow_software: true,
            })?))),
            BackendChoice::Auto => match GpuContext::new(&GpuOptions {
                adapter: cfg.adapter.clone(),
                allow_software: forced,
            }) {
                Ok(ctx) => Ok(Backend::Gpu(Arc::new(ctx))),
                Err(e) if forced => Err(e),
                Err(e) => {
                    tracing::info!("no hardware GPU, using the CPU backend ({e})");
                    Ok(Backend::Cpu)
                }
            },
        }
    }

    /// "cpu" or "gpu".
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu(_) => "gpu",
        }
    }

    /// The adapter's name, or the CPU's description.
    pub fn adapter(&self) -> String {
        match self {
            Backend::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
            Backend::Gpu(ctx) => ctx.adapter_name().to_string(),
        }
    }
}

/// Stage 1: depth image → organised cloud, on either backend. Built once per
/// calibration; buffers are reused frame after frame.
pub struct CloudStage {
    params: DepthToPointsParams,
    rays: RayTable,
    imp: CloudImpl,
}

enum CloudImpl {
    Cpu(Vec<glam::Vec4>),
    Gpu {
        ctx: Arc<GpuContext>,
        kernel: Box<gpu::depth_to_points::DepthToPoints>,
        bufs: Box<gpu::depth_to_points::DepthToPointsBuffers>,
    },
}

impl CloudStage {
    /// Prepare the stage for one camera.
    pub fn new(backend: &Backend, calib: &CameraCalibration, cfg: &CloudConfig) -> Result<Self> {
        calib.validate().map_err(Error::Config)?;
        cfg.validate().map_err(Error::Config)?;
        let rays = calib.ray_table();
        let params = DepthToPointsParams::new(&rays, cfg);
        let imp = match backend {
            Backend::Cpu => CloudImpl::Cpu(vec![glam::Vec4::ZERO; rays.rays.len()]),
            Backend::Gpu(ctx) => {
                let kernel = gpu::depth_to_points::DepthToPoints::new(ctx)?;
                let bufs = kernel.buffers(ctx, calib.width, calib.height)?;
                bufs.write_rays(ctx, &rays)?;
                bufs.write_params(ctx, &params)?;
                CloudImpl::Gpu {
                    ctx: ctx.clone(),
                    kernel: Box::new(kernel),
                    bufs: Box::new(bufs),
                }
            }
        };
        Ok(CloudStage { params, rays, imp })
    }

    fn check(&self, frame: &DepthFrame) -> Result<()> {
        if (frame.width, frame.height) != (self.rays.width, self.rays.height) {
            return Err(Error::Frame(format!(
                "depth frame is {}x{} but the calibration is for {}x{}",
                frame.width, frame.height, self.rays.width, self.rays.height
            )));
        }
        Ok(())
    }

    /// Convert one frame and return the cloud (a readback on the GPU backend).
    pub fn run(&mut self, frame: &DepthFrame) -> Result<OrganisedCloud> {
        self.check(frame)?;
        let points = match &mut self.imp {
            CloudImpl::Cpu(out) => {
                cpu::depth_to_points::depth_to_points(&self.params, &frame.data, &self.rays.rays, out)?;
                out.clone()
            }
            CloudImpl::Gpu { ctx, kernel, bufs } => kernel.run(ctx, bufs, &self.params, &frame.data)?,
        };
        Ok(OrganisedCloud {
            width: frame.width,
            height: frame.height,
            points,
        })
    }

    /// The CPU backend's cloud of the last frame (`None` on the GPU backend).
    pub fn cpu_points(&self) -> Option<&[glam::Vec4]> {
        match &self.imp {
            CloudImpl::Cpu(p) => Some(p),
            CloudImpl::Gpu { .. } => None,
        }
    }

    /// Convert one frame and leave the result where the backend keeps it
    /// (for benchmarks and later stages): no readback, no allocation.
    pub fn run_in_place(&mut self, frame: &DepthFrame) -> Result<()> {
        self.check(frame)?;
        match &mut self.imp {
            CloudImpl::Cpu(out) => {
                cpu::depth_to_points::depth_to_points(&self.params, &frame.data, &self.rays.rays, out)
            }
            CloudImpl::Gpu { ctx, kernel, bufs } => {
                bufs.write_depth(ctx, &frame.data)?;
                let mut enc = ctx.device.create_command_encoder(&Default::default());
                kernel.dispatch(&mut enc, bufs)?;
                ctx.submit(enc.finish());
                ctx.wait()
            }
        }
    }
}

/// Which depth pixels may hold spears.
pub enum BoxMask<'a> {
    /// Every pixel.
    None,
    /// Pixels inside the boxes (grown by 4 px) of these labels (simulated truth).
    Labels {
        labels: &'a [u16],
        spears: &'a std::collections::HashSet<u16>,
    },
    /// A detector's RGB boxes (inclusive pixel index boxes x0, y0, x1, y1),
    /// warped into depth space through the homography: `rgb_of` is the RGB
    /// pixel of every depth pixel ([`crate::cpu::mask_warp::rgb_table`]).
    /// The test is the `mask_warp` kernel's.
    Boxes {
        boxes: &'a [glam::Vec4],
        rgb_of: &'a [glam::Vec2],
        margin: f32,
        /// Where the depth camera was, in its present frame, when the boxes
        /// were made (metres; zero for boxes of this very frame): a point is
        /// tested at the depth pixel it had then. [`crate::engine::Engine`]
        /// sets it from the odometry when the detector runs on its own thread.
        shift: [f32; 3],
    },
}

impl BoxMask<'_> {
    /// The mask's per-pixel tables cover a frame of `n` pixels (an error
    /// naming both sizes otherwise).
    pub fn check(&self, n: usize) -> Result<()> {
        match self {
            BoxMask::None => Ok(()),
            BoxMask::Labels { labels, .. } if labels.len() < n => Err(Error::Frame(format!(
                "label image has {} pixels, the frame {n}",
                labels.len()
            ))),
            BoxMask::Boxes { rgb_of, .. } if rgb_of.len() < n => Err(Error::Frame(format!(
                "mask table has {} pixels, the frame {n}",
                rgb_of.len()
            ))),
            _ => Ok(()),
        }
    }
}

/// Milliseconds each stage of the last frame took (wall clock, this thread).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub cloud: f64,
    pub plane: f64,
    pub residual: f64,
    pub cluster: f64,
    pub models: f64,
}

/// What one frame gave.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrameOutput {
    /// The soil plane (unit normal towards the camera), `None` when none was found.
    pub plane: Option<[f64; 4]>,
    /// Spear models, camera frame, in cluster order (largest cluster first).
    pub spears: Vec<SpearObservation>,
    /// Points left after the soil band, the points below it and the mask.
    pub residual: usize,
    /// Clusters within the size limits.
    pub clusters: usize,
    pub ms: StageTimes,
}

/// The CPU backend's whole frame, allocation-free in the steady state.
pub struct FramePipeline {
    pub cfg: SpearPipelineConfig,
    cloud: CloudStage,
    ransac: RansacWork,
    /// Per pixel: 0 when the point is removed by the residual pass, else the
    /// `w` it keeps (its box tag with a detector's boxes, 1 otherwise).
    flags: Vec<u32>,
    rest: Vec<glam::Vec4>,
    voxels: cpu::cluster::VoxelWork,
    size: Vec<u32>,
    slot: Vec<u32>,
    roots: Vec<u32>,
    offsets: Vec<u32>,
    members: Vec<u32>,
    kept: Vec<u32>,
    scratch: SpearScratch,
    truth_mask: Option<OrganisedCloud>,
    /// The depth camera, for boxes made at an earlier pose (`cpu::residual::mask_pixel`).
    mask_params: crate::layout::ResidualParams,
    out: FrameOutput,
}

impl FramePipeline {
    /// A pipeline for `calib`'s camera, every buffer sized for its frames.
    pub fn new(calib: &CameraCalibration, cloud: &CloudConfig, cfg: SpearPipelineConfig) -> Result<Self> {
        let n = calib.width as usize * calib.height as usize;
        let c = cfg.cluster.max_size.min(n);
        Ok(FramePipeline {
            cloud: CloudStage::new(&Backend::Cpu, calib, cloud)?,
            ransac: RansacWork::with_capacity(&cfg.soil.ransac, n),
            flags: vec![0; n],
            rest: Vec::with_capacity(n),
            voxels: cpu::cluster::VoxelWork::with_capacity(n),
            size: Vec::with_capacity(n),
            slot: Vec::with_capacity(n),
            roots: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 1),
            offsets: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 2),
            members: Vec::with_capacity(n),
            kept: Vec::with_capacity(c),
            scratch: SpearScratch::with_capacity(c),
            truth_mask: None,
            mask_params: crate::layout::ResidualParams::default().with_camera(calib),
            out: FrameOutput {
                spears: Vec::with_capacity(n / cfg.cluster.min_size.max(1) + 1),
                ..Default::default()
            },
            cfg,
        })
    }

    /// One frame, Figure 3.14 top to bottom.
    pub fn run(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<&FrameOutput> {
        let t = std::time::Instant::now();
        self.out.spears.clear();
        (self.out.residual, self.out.clusters) = (0, 0);
        self.out.ms = StageTimes::default();
        // Section 3.2: depth image → organised cloud (camera frame, metres).
        self.cloud.run_in_place(depth)?;
        let t1 = lap(&mut self.out.ms.cloud, t);
        // Sections 3.3.4-3.3.5: the soil plane.
        self.out.plane = self.soil_plane()?;
        let t2 = lap(&mut self.out.ms.plane, t1);
        let Some(plane) = self.out.plane else {
            return Ok(&self.out);
        };
        // Sections 3.3 and 3.4: the soil band and what lies below it removed,
        // and everything outside the CNN's boxes (warped into depth space by
        // the homography), in one pass: the thesis' early removal of points.
        self.residual(plane, mask)?;
        let t3 = lap(&mut self.out.ms.residual, t2);
        // Section 3.6: Euclidean clusters.
        self.clusters();
        let t4 = lap(&mut self.out.ms.cluster, t3);
        // Sections 3.5.3 and 3.6.1: the CP filter, then a spear model per cluster.
        self.models(plane);
        lap(&mut self.out.ms.models, t4);
        Ok(&self.out)
    }

    fn points(&self) -> &[glam::Vec4] {
        self.cloud.cpu_points().unwrap_or(&[])
    }

    fn soil_plane(&mut self) -> Result<Option<[f64; 4]>> {
        let soil = &self.cfg.soil;
        let points = self.cloud.cpu_points().unwrap_or(&[]);
        Ok(match soil.method {
            PlaneMethod::Ransac => crate::soil::ransac_with(&soil.ransac, points, &mut self.ransac).plane,
            PlaneMethod::Mhm => {
                crate::soil::mhm_cpu(&soil.mhm, self.cloud.rays.width, self.cloud.rays.height, points)?.plane
            }
        })
    }

    /// Keep a point when it is valid, outside the soil band and above the
    /// soil (`plane_filter`'s test, then a positive f64 height: the reference's
    /// two steps) and inside the mask (`mask_warp`'s test).
    fn residual(&mut self, plane: [f64; 4], mask: &BoxMask) -> Result<()> {
        use rayon::prelude::*;
        if let BoxMask::Labels { labels, spears } = mask {
            let mut m = self.truth_mask.take().unwrap_or_else(|| OrganisedCloud {
                width: self.cloud.rays.width,
                height: self.cloud.rays.height,
                points: Vec::new(),
            });
            m.points.clear();
            m.points.extend_from_slice(self.points());
            crate::engine::truth_label_mask(labels, spears, &mut m);
            self.truth_mask = Some(m);
        }
        let band = PlaneFilterParams {
            plane: plane.map(|v| v as f32),
            below: self.cfg.soil.band_below,
            above: self.cfg.soil.band_above,
            mode: 1,
            n_points: 0,
        };
        let points = self.cloud.cpu_points().unwrap_or(&[]);
        let n = points.len();
        mask.check(n)?;
        let boxes = match mask {
            BoxMask::Boxes {
                boxes,
                rgb_of,
                margin,
                shift,
            } => {
                self.mask_params.set_shift(*shift);
                Some((*boxes, *rgb_of, *margin))
            }
            _ => None,
        };
        let mask_params = &self.mask_params;
        let truth = self
            .truth_mask
            .as_ref()
            .filter(|_| matches!(mask, BoxMask::Labels { .. }));
        const CHUNK: usize = 8192;
        self.flags[..n].par_chunks_mut(CHUNK).enumerate().for_each(|(c, f)| {
            for (k, flag) in f.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                let p = points[i];
                let mut tag = (cpu::plane_filter::keep(&band, p) && crate::spear::height_above(&plane, p) > 0.0) as u32;
                if tag != 0 {
                    if let Some((boxes, rgb_of, m)) = boxes {
                        tag = cpu::residual::box_tag(mask_params, p, i, rgb_of, boxes, m);
                    } else if let Some(t) = truth {
                        tag = (t.points[i].w != 0.0) as u32;
                    }
                }
                *flag = tag;
            }
        });
        self.rest.clear();
        self.rest.extend(
            points
                .iter()
                .zip(&self.flags[..n])
                .filter(|(_, &f)| f != 0)
                .map(|(p, &f)| p.truncate().extend(f as f32)),
        );
        self.out.residual = self.rest.len();
        Ok(())
    }

    /// Label the residual points, keep the clusters within the size limits
    /// and lay their members out cluster by cluster (largest first, ties by
    /// smallest index; members ascending: `clusters_from_labels`' order).
    fn clusters(&mut self) {
        let cfg = &self.cfg.cluster;
        let n = self.rest.len();
        let origin = cpu::cluster::min_corner(&self.rest);
        self.voxels.run(&self.rest, cfg.tolerance, origin);
        let labels = &self.voxels.labels;
        self.size.clear();
        self.size.resize(n, 0);
        for &l in labels {
            self.size[l as usize] += 1;
        }
        self.roots.clear();
        self.roots.extend((0..n as u32).filter(|&i| {
            labels[i as usize] == i && (cfg.min_size..=cfg.max_size).contains(&(self.size[i as usize] as usize))
        }));
        let size = &self.size;
        self.roots
            .sort_unstable_by_key(|&r| (std::cmp::Reverse(size[r as usize]), r));
        self.slot.clear();
        self.slot.resize(n, u32::MAX);
        self.offsets.clear();
        let mut acc = 0u32;
        for (k, &r) in self.roots.iter().enumerate() {
            self.slot[r as usize] = k as u32;
            self.offsets.push(acc);
            acc += size[r as usize];
        }
        self.offsets.push(acc);
        self.members.clear();
        self.members.resize(acc as usize, 0);
        // Fill cursors start at each cluster's offset (reusing `size` for them).
        for (k, &r) in self.roots.iter().enumerate() {
            self.size[r as usize] = self.offsets[k];
        }
        for (i, &l) in labels.iter().enumerate() {
            if self.slot[l as usize] != u32::MAX {
                let c = &mut self.size[l as usize];
                self.members[*c as usize] = i as u32;
                *c += 1;
            }
        }
        self.out.clusters = self.roots.len();
    }

    fn models(&mut self, plane: [f64; 4]) {
        for k in 0..self.roots.len() {
            let members = &self.members[self.offsets[k] as usize..self.offsets[k + 1] as usize];
            let kept: &[u32] = if self.cfg.no_cp_filter {
                members
            } else {
                crate::spear::cp_filter_with(
                    &self.cfg.cp_filter,
                    plane,
                    &self.rest,
                    members,
                    &mut self.scratch,
                    &mut self.kept,
                );
                &self.kept
            };
            if let Some(m) =
                crate::spear::spear_model_with(&self.cfg.model, plane, &self.rest, kept, k, &mut self.scratch)
            {
                self.out.spears.push(m);
            }
        }
    }
}

/// Store the milliseconds since `t` in `slot`; return now.
fn lap(slot: &mut f64, t: std::time::Instant) -> std::time::Instant {
    let now = std::time::Instant::now();
    *slot = (now - t).as_secs_f64() * 1e3;
    now
}
