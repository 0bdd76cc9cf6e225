//! Every way a frame is perceived (thesis Figure 3.14: depth → cloud → soil
//! plane → residual → clusters → CP filter → spear models), side by side:
//!
//! - [`cpu::FramePipeline`]: the CPU backend's whole frame, allocation-free;
//! - [`gpu::GpuFramePipeline`]: the GPU backend's whole frame, one
//!   submission and one readback (RANSAC or MHM);
//! - [`staged::StagedPipeline`]: stage by stage, each stage on the backend
//!   with its own submission (the reference the two whole-frame paths are
//!   tested against).
//!
//! The engine holds one [`Perceiver`]; none of these calls up into it.

pub mod cpu;
pub mod gpu;
pub mod staged;

use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::calib::CameraCalibration;
use crate::cloud::CloudConfig;
use crate::cluster::ClusterConfig;
use crate::error::Result;
use crate::frame::DepthFrame;
use crate::mask::BoxMask;
use crate::soil::SoilConfig;
use crate::spear::{CpFilterConfig, SpearModelConfig, SpearObservation};

/// The per-frame geometry's sections, as the perceivers take them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceiveConfig {
    pub soil: SoilConfig,
    pub cluster: ClusterConfig,
    pub cp_filter: CpFilterConfig,
    pub model: SpearModelConfig,
    /// Skip the CP filter (for comparisons).
    pub no_cp_filter: bool,
}

impl PerceiveConfig {
    /// For field frames: far spears show few points (30-60 at 2-3 m), so
    /// clusters of 15 points are kept; the thesis' 100 is for near clouds.
    pub fn for_field(mut self) -> Self {
        self.cluster.min_size = self.cluster.min_size.min(15);
        self
    }
}

/// Milliseconds each stage of the last frame took (wall clock on the CPU,
/// timestamp queries on the GPU where the adapter has them).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    pub cloud: f64,
    pub plane: f64,
    pub residual: f64,
    pub cluster: f64,
    pub models: f64,
}

/// What one frame gave.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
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

/// The one perceiver an engine holds, chosen by backend.
pub enum Perceiver {
    Cpu(Box<cpu::FramePipeline>),
    Gpu(Box<gpu::GpuFramePipeline>),
}

impl Perceiver {
    /// The CPU frame on the CPU backend, the one-submission frame on a GPU.
    /// `gpu_max_clusters` sizes the GPU frame's readback (0: its default).
    pub fn new(
        backend: &Backend,
        calib: &CameraCalibration,
        cloud: &CloudConfig,
        cfg: PerceiveConfig,
        gpu_max_clusters: u32,
    ) -> Result<Self> {
        Ok(match backend {
            Backend::Cpu => Perceiver::Cpu(Box::new(cpu::FramePipeline::new(calib, cloud, cfg)?)),
            Backend::Gpu(ctx) => Perceiver::Gpu(Box::new(gpu::GpuFramePipeline::new(
                ctx.clone(),
                calib,
                cloud,
                cfg,
                gpu_max_clusters,
            )?)),
        })
    }

    /// One frame under `mask`.
    pub fn run(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<&FrameOutput> {
        match self {
            Perceiver::Cpu(p) => p.run(depth, mask),
            Perceiver::Gpu(p) => p.run(depth, mask),
        }
    }

    /// What the last frame gave (empty before the first; stale after an error).
    pub fn output(&self) -> &FrameOutput {
        match self {
            Perceiver::Cpu(p) => p.output(),
            Perceiver::Gpu(p) => p.output(),
        }
    }

    /// The last frame's residual points with their cluster labels (the CPU
    /// backend keeps them; the GPU backends read back only the models).
    pub fn residual_cloud(&self) -> Option<Vec<([f32; 3], u32)>> {
        match self {
            Perceiver::Cpu(p) => Some(p.residual_cloud()),
            _ => None,
        }
    }

    /// Does this perceiver run on a GPU?
    pub fn on_gpu(&self) -> bool {
        !matches!(self, Perceiver::Cpu(_))
    }

    /// How this perceiver runs a frame, for logs.
    pub fn describe(&self) -> &'static str {
        match self {
            Perceiver::Cpu(_) => "the whole frame on the CPU",
            Perceiver::Gpu(_) => "the whole frame in one GPU submission",
        }
    }
}
