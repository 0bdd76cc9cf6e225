//! `cloud`: a depth image (16-bit PNG/TIFF, millimetres) → organised point cloud.

use std::path::PathBuf;

use asparagus_vision::{io::pcd, Backend, BackendChoice, CloudStage};
use serde::Serialize;

use super::{Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Depth image: 16-bit PNG or TIFF, millimetres; or the first frame of
    /// `mcap:FILE` (a ROS 2 bag) or `dir:FOLDER`.
    #[arg(long)]
    depth: PathBuf,
    /// Camera calibration (TOML, `calibration/*.toml`); a bag's CameraInfo
    /// or a folder's rig.toml serves when none is named.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// auto (a hardware GPU when there is one, else the CPU), cpu, or gpu (any adapter, lavapipe included).
    #[arg(long, value_enum, default_value = "auto")]
    backend: BackendChoice,
    /// Write the cloud here as binary PCD.
    #[arg(long)]
    out: Option<PathBuf>,
    /// With --out: write only the valid points, as an unorganised cloud.
    #[arg(long)]
    dense: bool,
    /// Nearest valid depth, metres (default: `[cloud] z_min`, 0.1).
    #[arg(long)]
    z_min: Option<f32>,
    /// Farthest valid depth, metres (default: `[cloud] z_max`, 8.0).
    #[arg(long)]
    z_max: Option<f32>,
}

#[derive(Serialize)]
struct CloudReport {
    depth: PathBuf,
    width: u32,
    height: u32,
    valid_points: usize,
    bbox_min: Option<[f32; 3]>,
    bbox_max: Option<[f32; 3]>,
    backend: &'static str,
    adapter: String,
    out: Option<PathBuf>,
}

impl Report for CloudReport {
    fn text(&self) -> String {
        format!(
            "{}x{} depth → {} valid points\nbbox min {:?}  max {:?} (m, camera frame)\nbackend {} on {}\n",
            self.width, self.height, self.valid_points, self.bbox_min, self.bbox_max, self.backend, self.adapter
        )
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let (frame, calib) = super::read_depth(&a.depth, a.calib.as_deref(), &ctx.cfg)?;
    let mut cloud_cfg = ctx.cfg.cloud.clone();
    cloud_cfg.z_min = a.z_min.unwrap_or(cloud_cfg.z_min);
    cloud_cfg.z_max = a.z_max.unwrap_or(cloud_cfg.z_max);
    let backend = Backend::select(a.backend, &ctx.cfg.gpu)?;
    let cloud = CloudStage::new(&backend, &calib, &cloud_cfg)?.run(&frame)?;
    if let Some(out) = &a.out {
        if a.dense {
            let pts: Vec<_> = cloud.points.iter().copied().filter(|p| p.w > 0.0).collect();
            let dense = asparagus_vision::OrganisedCloud {
                width: pts.len() as u32,
                height: 1,
                points: pts,
            };
            pcd::write_pcd_binary(out, &dense)?;
        } else {
            pcd::write_pcd_binary(out, &cloud)?;
        }
    }
    let (lo, hi) = cloud.bbox().map_or((None, None), |(a, b)| (Some(a), Some(b)));
    ctx.emit(&CloudReport {
        depth: a.depth,
        width: cloud.width,
        height: cloud.height,
        valid_points: cloud.valid_count(),
        bbox_min: lo,
        bbox_max: hi,
        backend: backend.name(),
        adapter: backend.adapter(),
        out: a.out,
    })
}
