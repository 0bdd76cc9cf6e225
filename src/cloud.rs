//! Stage 1, depth image → organised cloud (thesis section 3.2, eq. 3.1): the
//! `[cloud]` section and the stage that runs `depth_to_points` on either
//! backend.

use std::sync::Arc;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::calib::{CameraCalibration, RayTable};
use crate::check;
use crate::cpu;
use crate::error::{Error, Result};
use crate::frame::{DepthFrame, OrganisedCloud};
use crate::gpu::{self, GpuContext};
use crate::layout::DepthToPointsParams;

/// The `[cloud]` section: which returns become points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CloudConfig {
    /// Nearest valid depth along the optical axis, metres (default 0.1).
    pub z_min: f32,
    /// Farthest valid depth along the optical axis, metres (default 8.0).
    pub z_max: f32,
    /// Optional crop box in the bed frame (thesis line ~3270: the cloud is
    /// cropped to the asparagus bed before the plane is fitted). Unset by default.
    pub crop: Option<CropBox>,
}

impl Default for CloudConfig {
    fn default() -> Self {
        CloudConfig {
            z_min: 0.1,
            z_max: 8.0,
            crop: None,
        }
    }
}

impl CloudConfig {
    /// Finite, 0 <= z_min <= z_max, and a well-formed crop box.
    pub fn validate(&self) -> Result<()> {
        check::non_negative("cloud", "z_min", self.z_min)?;
        check::positive("cloud", "z_max", self.z_max)?;
        check::ordered("cloud", "z_min", self.z_min, "z_max", self.z_max)?;
        if let Some(c) = &self.crop {
            c.validate()?;
        }
        Ok(())
    }

    /// The `depth_to_points` uniform for a camera's ray table.
    pub fn params(&self, rays: &RayTable) -> DepthToPointsParams {
        let (crop_enabled, rows, lo, hi) = match &self.crop {
            Some(c) => (1, c.bed_from_camera, c.min, c.max),
            None => (0, [[0.0; 4]; 3], [0.0; 3], [0.0; 3]),
        };
        DepthToPointsParams {
            width: rays.width,
            height: rays.height,
            crop_enabled,
            depth_scale: rays.depth_scale,
            z_min: self.z_min,
            z_max: self.z_max,
            bed_row0: rows[0],
            bed_row1: rows[1],
            bed_row2: rows[2],
            crop_min: [lo[0], lo[1], lo[2], 0.0],
            crop_max: [hi[0], hi[1], hi[2], 0.0],
            ..Default::default()
        }
    }
}

/// An axis-aligned box in the bed frame. `bed_from_camera` is the rigid
/// transform taking a camera-frame point into the bed frame, as the top three
/// rows of a 4x4 matrix (rotation | translation), metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CropBox {
    /// Rows of [R | t], camera frame → bed frame, metres.
    pub bed_from_camera: [[f32; 4]; 3],
    /// The box's lowest corner in the bed frame, metres.
    pub min: [f32; 3],
    /// The box's highest corner in the bed frame, metres.
    pub max: [f32; 3],
}

impl CropBox {
    /// The bed frame of a camera mounted `height` metres above a flat bed and
    /// pitched down by `tilt_deg` from horizontal, looking along the row
    /// (AHR-1: 0.95 m, 45°). Bed frame: x along the row, y across it, z up
    /// from the soil; camera frame: x right, y down, z forward.
    pub fn from_mount(height: f32, tilt_deg: f32, min: [f32; 3], max: [f32; 3]) -> Self {
        let t = tilt_deg.to_radians();
        let (s, c) = (t.sin(), t.cos());
        // Camera axes in the bed frame: x_cam -> -y_bed; y_cam -> (-s, 0, -c); z_cam -> (c, 0, -s).
        CropBox {
            bed_from_camera: [[0.0, -s, c, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -c, -s, height]],
            min,
            max,
        }
    }

    fn validate(&self) -> Result<()> {
        for (i, v) in self.bed_from_camera.iter().flatten().enumerate() {
            check::finite(
                "cloud.crop",
                &format!("bed_from_camera[{}][{}]", i / 4, i % 4),
                *v as f64,
            )?;
        }
        for i in 0..3 {
            check::finite("cloud.crop", &format!("min[{i}]"), self.min[i])?;
            check::finite("cloud.crop", &format!("max[{i}]"), self.max[i])?;
            check::ordered(
                "cloud.crop",
                &format!("min[{i}]"),
                self.min[i],
                &format!("max[{i}]"),
                self.max[i],
            )?;
        }
        Ok(())
    }
}

/// Stage 1 on either backend. Built once per calibration; buffers are reused
/// frame after frame.
pub struct CloudStage {
    params: DepthToPointsParams,
    rays: RayTable,
    imp: CloudImpl,
}

enum CloudImpl {
    /// The points, the valid ones as columns, and whether the last frame
    /// wrote the points (`run_in_place_with` without them writes the columns alone).
    Cpu(Vec<glam::Vec4>, crate::columns::ValidColumns, bool),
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
        cfg.validate()?;
        let rays = calib.ray_table();
        let params = cfg.params(&rays);
        let imp = match backend {
            Backend::Cpu => CloudImpl::Cpu(
                vec![glam::Vec4::ZERO; rays.rays.len()],
                crate::columns::ValidColumns::with_capacity(rays.rays.len()),
                false,
            ),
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

    /// The frame size this stage takes.
    pub fn size(&self) -> (u32, u32) {
        (self.rays.width, self.rays.height)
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
            CloudImpl::Cpu(out, cols, fresh) => {
                *fresh = false;
                cpu::depth_to_points::depth_to_points_columns(&self.params, &frame.data, &self.rays.rays, out, cols)?;
                *fresh = true;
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

    /// The CPU backend's cloud of the last frame (`None` on the GPU
    /// backend, and where the last frame made its valid columns alone).
    pub fn cpu_points(&self) -> Option<&[glam::Vec4]> {
        match &self.imp {
            CloudImpl::Cpu(p, _, true) => Some(p),
            _ => None,
        }
    }

    /// The CPU backend's valid points of the last frame's cloud, as
    /// columns (`None` on the GPU backend).
    pub fn cpu_valid(&self) -> Option<crate::columns::Columns<'_>> {
        match &self.imp {
            CloudImpl::Cpu(_, c, _) => Some(c.view()),
            CloudImpl::Gpu { .. } => None,
        }
    }

    /// Convert one frame and leave the result where the backend keeps it
    /// (for benchmarks and later stages): no readback, no allocation.
    pub fn run_in_place(&mut self, frame: &DepthFrame) -> Result<()> {
        self.run_in_place_with(frame, true)
    }

    /// [`Self::run_in_place`]; on the CPU backend without `points`, only
    /// the valid columns are made ([`Self::cpu_points`] is then `None`).
    pub fn run_in_place_with(&mut self, frame: &DepthFrame, points: bool) -> Result<()> {
        self.check(frame)?;
        match &mut self.imp {
            CloudImpl::Cpu(out, cols, fresh) => {
                *fresh = false;
                if points {
                    cpu::depth_to_points::depth_to_points_columns(
                        &self.params,
                        &frame.data,
                        &self.rays.rays,
                        out,
                        cols,
                    )?;
                } else {
                    cpu::depth_to_points::depth_to_columns(&self.params, &frame.data, &self.rays.rays, cols)?;
                }
                *fresh = points;
                Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mount_transform_puts_the_optical_axis_hit_on_the_soil() {
        // A camera 0.95 m up at 45°: the optical axis meets the soil at range 0.95 * sqrt(2).
        let b = CropBox::from_mount(0.95, 45.0, [0.0; 3], [0.0; 3]);
        let p = [0.0f32, 0.0, 0.95 * 2f32.sqrt()];
        let z = b.bed_from_camera[2][0] * p[0]
            + b.bed_from_camera[2][1] * p[1]
            + b.bed_from_camera[2][2] * p[2]
            + b.bed_from_camera[2][3];
        assert!(z.abs() < 1e-6, "{z}");
    }

    #[test]
    fn the_valid_range_is_checked() {
        let ok = CloudConfig::default();
        assert!(ok.validate().is_ok());
        for (z_min, z_max, field) in [
            (-0.1, 8.0, "z_min"),
            (0.1, f32::NAN, "z_max"),
            (0.1, 0.0, "z_max"),
            (3.0, 2.0, "z_min"),
        ] {
            let e = CloudConfig {
                z_min,
                z_max,
                crop: None,
            }
            .validate()
            .unwrap_err()
            .to_string();
            assert!(e.contains("[cloud]") && e.contains(field), "{e}");
        }
        let mut crop = CropBox::from_mount(1.0, 45.0, [0.0; 3], [1.0; 3]);
        crop.min[2] = 2.0;
        let e = CloudConfig { crop: Some(crop), ..ok }
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("[cloud.crop] min[2]"), "{e}");
    }
}
