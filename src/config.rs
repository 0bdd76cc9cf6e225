//! Every tunable of the engine in one typed tree (serde + TOML), grouped by
//! stage; each stage receives only its own section. Defaults are documented
//! on each field.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The whole configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub cloud: CloudConfig,
    pub soil: crate::soil::SoilConfig,
    /// Euclidean clustering (PCL's defaults of the thesis: 0.02 m, 100..25000).
    pub cluster: crate::cluster::ClusterConfig,
    /// The closest-point filter.
    pub cp_filter: crate::spear::CpFilterConfig,
    /// Spear models.
    pub model: crate::spear::SpearModelConfig,
    pub gpu: GpuConfig,
    /// Lengths of detections whose top may be hidden left out of the
    /// register's mean (off by default, as in the thesis).
    pub top_view: crate::spear::TopViewConfig,
}

impl Config {
    /// The per-frame geometry's sections, as the engine, the evals and the
    /// bench take them (CP filter on).
    pub fn spear_pipeline(&self) -> crate::spear::SpearPipelineConfig {
        crate::spear::SpearPipelineConfig {
            soil: self.soil.clone(),
            cluster: self.cluster.clone(),
            cp_filter: self.cp_filter.clone(),
            model: self.model.clone(),
            no_cp_filter: false,
        }
    }

    /// Read a TOML configuration file; absent fields take their defaults.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let cfg: Config = toml::from_str(&text).map_err(|e| Error::format(path, format!("config TOML: {e}")))?;
        cfg.cloud
            .validate()
            .map_err(|w| Error::format(path, format!("[cloud]: {w}")))?;
        Ok(cfg)
    }
}

/// `depth_to_points`: which returns become points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloudConfig {
    /// Nearest valid depth along the optical axis, metres (default 0.1).
    pub z_min: f32,
    /// Farthest valid depth along the optical axis, metres (default 8.0).
    pub z_max: f32,
    /// Optional crop box in the bed frame (thesis line ~3270: the cloud is
    /// cropped to the asparagus bed before the plane is fitted). Off by default.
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
    /// Check ranges.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(self.z_min.is_finite() && self.z_max.is_finite() && self.z_min >= 0.0 && self.z_min <= self.z_max) {
            return Err(format!(
                "valid range [z_min, z_max] = [{}, {}] must be finite with 0 <= z_min <= z_max",
                self.z_min, self.z_max
            ));
        }
        if let Some(c) = &self.crop {
            c.validate()?;
        }
        Ok(())
    }
}

/// An axis-aligned box in the bed frame. `bed_from_camera` is the rigid
/// transform taking a camera-frame point into the bed frame, as the top three
/// rows of a 4x4 matrix (rotation | translation), metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropBox {
    pub bed_from_camera: [[f32; 4]; 3],
    pub min: [f32; 3],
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
        // Camera axes expressed in the bed frame:
        //   x_cam -> -y_bed; y_cam -> (-s, 0, -c) in (x, ., z); z_cam -> (c, 0, -s).
        CropBox {
            bed_from_camera: [[0.0, -s, c, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -c, -s, height]],
            min,
            max,
        }
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let finite = self
            .bed_from_camera
            .iter()
            .flatten()
            .chain(&self.min)
            .chain(&self.max)
            .all(|v| v.is_finite());
        if !finite {
            return Err("crop box values must be finite".into());
        }
        if (0..3).any(|i| self.min[i] > self.max[i]) {
            return Err(format!("crop box min {:?} exceeds max {:?}", self.min, self.max));
        }
        Ok(())
    }
}

/// GPU backend settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpuConfig {
    /// Pick the adapter whose name contains this substring (case-insensitive);
    /// the `ASPARAGUS_ADAPTER` environment variable overrides it.
    pub adapter: Option<String>,
    /// Clusters one GPU frame keeps: the size of its one readback (0 = 256).
    pub max_clusters: u32,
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
    fn defaults_round_trip_through_toml() {
        let c = Config::default();
        let s = toml::to_string(&c).unwrap();
        assert_eq!(toml::from_str::<Config>(&s).unwrap(), c);
    }
}
