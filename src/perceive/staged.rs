//! Stage by stage: each stage on the backend with its own submission, the
//! reference the whole-frame paths are tested against, and the GPU
//! backend's path with MHM (whose l_max choice runs on the host).

use glam::Vec4;

use super::{FrameOutput, PerceiveConfig};
use crate::backend::Backend;
use crate::calib::CameraCalibration;
use crate::cloud::{CloudConfig, CloudStage};
use crate::error::Result;
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::layout::{MaskWarpParams, ResidualParams};
use crate::mask::{tag_shifted, truth_label_mask, BoxMask};
use crate::spear::{cp_filter, height_above, spear_model_with, stack_fragments, SpearObservation, SpearScratch};
use crate::{cluster, cpu, gpu, soil};

/// One frame's soil plane and spears (camera frame): the plane is fitted on
/// `cloud`, the spears are modelled from `masked` (the cloud after the
/// detector's box mask; pass `cloud` again when there is none). Plane and
/// clusters run on `backend`; the CP filter and the models are the f64
/// references.
pub fn observe(
    cfg: &PerceiveConfig,
    backend: &Backend,
    cloud: &OrganisedCloud,
    masked: &OrganisedCloud,
) -> Result<(Option<[f64; 4]>, Vec<SpearObservation>)> {
    let mut out = FrameOutput::default();
    observe_into(cfg, backend, cloud, masked, &mut out)?;
    Ok((out.plane, out.spears))
}

/// [`observe`], with each cluster's pixels (indices into the organised
/// cloud, by cluster id; a model's `cluster_id` picks its list) before the
/// CP filter, and the pixels the mask kept: what `eval failures` reads
/// the truth's labels through.
pub fn observe_traced(
    cfg: &PerceiveConfig,
    backend: &Backend,
    cloud: &OrganisedCloud,
    masked: &OrganisedCloud,
) -> Result<Traced> {
    let mut out = FrameOutput::default();
    let mut clusters = Vec::new();
    observe_with(cfg, backend, cloud, masked, &mut out, Some(&mut clusters))?;
    Ok(Traced {
        plane: out.plane,
        spears: out.spears,
        clusters,
        kept: masked.points.iter().map(|p| p.w > 0.0).collect(),
    })
}

fn observe_into(
    cfg: &PerceiveConfig,
    backend: &Backend,
    cloud: &OrganisedCloud,
    masked: &OrganisedCloud,
    out: &mut FrameOutput,
) -> Result<()> {
    observe_with(cfg, backend, cloud, masked, out, None)
}

fn observe_with(
    cfg: &PerceiveConfig,
    backend: &Backend,
    cloud: &OrganisedCloud,
    masked: &OrganisedCloud,
    out: &mut FrameOutput,
    pixels: Option<&mut Vec<Vec<u32>>>,
) -> Result<()> {
    *out = FrameOutput::default();
    // Sections 3.3.4-3.3.5: the soil plane.
    let fit = soil::fit_plane(backend, cfg.soil.method, &cfg.soil, cloud)?;
    let Some(plane) = fit.plane else {
        return Ok(());
    };
    out.plane = Some(plane);
    // The soil band, and the points below it (not spears), removed.
    let (rest, idx) = soil::remove_plane_cpu(plane, cfg.soil.band_below, cfg.soil.band_above, &masked.points);
    let (rest, idx): (Vec<Vec4>, Vec<u32>) = rest
        .into_iter()
        .zip(idx)
        .filter(|(p, _)| height_above(&plane, *p) > 0.0)
        .unzip();
    out.residual = rest.len();
    // Section 3.6: Euclidean clusters.
    let clusters = cluster::extract(backend, &cfg.cluster, &rest)?;
    out.clusters = clusters.len();
    if let Some(px) = pixels {
        *px = clusters
            .iter()
            .map(|c| c.iter().map(|&i| idx[i as usize]).collect())
            .collect();
    }
    // Sections 3.5.3 and 3.6.1: the CP filter, then a spear model per
    // cluster (fragments too: `stack_fragments` joins or drops them).
    let mut scratch = SpearScratch::default();
    for (id, c) in clusters.iter().enumerate() {
        let kept = if cfg.no_cp_filter {
            c.clone()
        } else {
            cp_filter(&cfg.cp_filter, plane, &rest, c)
        };
        if let Some(m) = spear_model_with(&cfg.model, plane, &rest, &kept, id, &mut scratch) {
            out.spears.push(m);
        }
    }
    stack_fragments(&cfg.model, &mut out.spears);
    Ok(())
}

/// One frame traced through the stages ([`StagedPipeline::run_traced`]).
#[derive(Clone, Debug)]
pub struct Traced {
    pub plane: Option<[f64; 4]>,
    pub spears: Vec<SpearObservation>,
    /// Each cluster's pixels, by cluster id, before the CP filter.
    pub clusters: Vec<Vec<u32>>,
    /// Per pixel: a valid point the mask kept.
    pub kept: Vec<bool>,
}

/// The staged path for one camera: its cloud stage and, on a GPU, the
/// `mask_warp` kernel, built once.
pub struct StagedPipeline {
    pub cfg: PerceiveConfig,
    backend: Backend,
    cloud: CloudStage,
    mask_kernel: Option<gpu::mask_warp::MaskWarp>,
    /// The depth camera, for boxes made at an earlier pose.
    camera: ResidualParams,
    out: FrameOutput,
}

impl StagedPipeline {
    pub fn new(backend: &Backend, calib: &CameraCalibration, cloud: &CloudConfig, cfg: PerceiveConfig) -> Result<Self> {
        Ok(StagedPipeline {
            cfg,
            backend: backend.clone(),
            cloud: CloudStage::new(backend, calib, cloud)?,
            mask_kernel: None,
            camera: ResidualParams::default().with_camera(calib),
            out: FrameOutput::default(),
        })
    }

    /// What the last frame gave.
    pub fn output(&self) -> &FrameOutput {
        &self.out
    }

    /// One frame under `mask`.
    pub fn run(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<&FrameOutput> {
        let cloud = self.cloud.run(depth)?;
        mask.check(cloud.points.len())?;
        let masked = self.masked(&cloud, mask)?;
        observe_into(&self.cfg, &self.backend, &cloud, &masked, &mut self.out)?;
        Ok(&self.out)
    }

    /// [`StagedPipeline::run`] traced: each cluster's pixels
    /// ([`observe_traced`]) and which pixels the mask kept.
    pub fn run_traced(&mut self, depth: &DepthFrame, mask: &BoxMask) -> Result<Traced> {
        let cloud = self.cloud.run(depth)?;
        mask.check(cloud.points.len())?;
        let masked = self.masked(&cloud, mask)?;
        observe_traced(&self.cfg, &self.backend, &cloud, &masked)
    }

    /// The cloud with the points outside the mask removed, box tags in `w`.
    fn masked(&mut self, cloud: &OrganisedCloud, mask: &BoxMask) -> Result<OrganisedCloud> {
        Ok(match mask {
            BoxMask::None => cloud.clone(),
            BoxMask::Labels { labels, spears } => {
                let mut out = cloud.clone();
                truth_label_mask(labels, spears, &mut out);
                out
            }
            // Boxes of an earlier pose: the residual kernel's reprojection, on the CPU.
            BoxMask::Boxes {
                boxes,
                rgb_of,
                margin,
                shift,
            } if *shift != [0.0; 3] => {
                let mut camera = self.camera;
                camera.set_shift(*shift);
                tag_shifted(&camera, cloud, boxes, rgb_of, *margin)
            }
            BoxMask::Boxes {
                boxes, rgb_of, margin, ..
            } => {
                let n = cloud.points.len();
                let params = MaskWarpParams {
                    n_pixels: n as u32,
                    n_boxes: boxes.len() as u32,
                    margin: *margin,
                    _pad: 0,
                };
                let points = match &self.backend {
                    Backend::Gpu(ctx) => {
                        let k = match &self.mask_kernel {
                            Some(k) => k,
                            None => self.mask_kernel.insert(gpu::mask_warp::MaskWarp::new(ctx)?),
                        };
                        k.run(ctx, &params, rgb_of, boxes, &cloud.points)?
                    }
                    Backend::Cpu => {
                        let mut out = vec![Vec4::ZERO; n];
                        cpu::mask_warp::mask_warp(&params, rgb_of, boxes, &cloud.points, &mut out)?;
                        out
                    }
                };
                OrganisedCloud {
                    width: cloud.width,
                    height: cloud.height,
                    points,
                }
            }
        })
    }
}
