//! The per-frame pipeline (thesis Figure 3.14), one stage per line.
//!
//! Today it holds its first stage: depth → organised cloud. The stages after
//! it run one by one from `src/engine.rs` (mask, plane, clusters, CP filter,
//! spear models; see `spear::observe`); chaining them here into one GPU
//! submission per frame is still to do (see the README).

use std::sync::Arc;

use crate::calib::{CameraCalibration, RayTable};
use crate::config::{CloudConfig, GpuConfig};
use crate::cpu;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::gpu::{self, GpuContext, GpuOptions};
use crate::layout::DepthToPointsParams;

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
                ctx.queue.submit([enc.finish()]);
                ctx.wait()
            }
        }
    }
}
