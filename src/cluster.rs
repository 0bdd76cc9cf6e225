//! Clustering stage: Euclidean clusters of the points left after the soil
//! plane is removed (thesis section 3.6), on either backend.

use glam::Vec4;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::check;
use crate::cpu;
use crate::error::Result;

/// The `[cluster]` section: Euclidean cluster extraction (PCL's names). The
/// engine, `eval harvest` and `eval spears` keep clusters of 15 points and
/// more on field frames, where far spears show few points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterConfig {
    /// κr: points closer than this are in one cluster, metres (default 0.02).
    pub tolerance: f32,
    /// Clusters with fewer points are dropped (default 100).
    pub min_size: usize,
    /// Clusters with more points are dropped (default 25000).
    pub max_size: usize,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            tolerance: 0.02,
            min_size: 100,
            max_size: 25_000,
        }
    }
}

impl ClusterConfig {
    /// Every field in range (section `[cluster]`).
    pub fn validate(&self) -> Result<()> {
        check::positive("cluster", "tolerance", self.tolerance)?;
        check::range("cluster", "min_size", self.min_size, 1, usize::MAX)?;
        check::ordered("cluster", "min_size", self.min_size, "max_size", self.max_size)
    }
}

/// Clusters (sorted point indices, largest first) of `points` on `backend`.
pub fn extract(backend: &Backend, cfg: &ClusterConfig, points: &[Vec4]) -> Result<Vec<Vec<u32>>> {
    extract_with(backend, cfg, points, &mut cpu::cluster::VoxelWork::default())
}

/// [`extract`] with the CPU backend's buffers reused (as the frame pipeline
/// runs it); the cluster lists are new.
pub fn extract_with(
    backend: &Backend,
    cfg: &ClusterConfig,
    points: &[Vec4],
    work: &mut cpu::cluster::VoxelWork,
) -> Result<Vec<Vec<u32>>> {
    if !(cfg.tolerance > 0.0 && cfg.tolerance.is_finite()) {
        return Err(crate::Error::Config(format!(
            "cluster tolerance {} must be positive",
            cfg.tolerance
        )));
    }
    let origin = cpu::cluster::min_corner(points);
    match backend {
        Backend::Cpu => {
            work.run(points, cfg.tolerance, origin)?;
            Ok(cpu::cluster::clusters_from_labels(
                &work.labels,
                cfg.min_size,
                cfg.max_size,
            ))
        }
        Backend::Gpu(ctx) => {
            let labels = crate::gpu::cluster::Cluster::new(ctx)?.labels(ctx, points, cfg.tolerance, origin)?;
            Ok(cpu::cluster::clusters_from_labels(&labels, cfg.min_size, cfg.max_size))
        }
    }
}

/// The points farther than `threshold` from the plane a x + b y + c z + d = 0
/// (distance |a x + b y + c z + d| / |(a, b, c)|, in f64), in order.
pub fn outside_plane(points: &[Vec4], plane: [f64; 4], threshold: f64) -> Vec<Vec4> {
    let n = (plane[0] * plane[0] + plane[1] * plane[1] + plane[2] * plane[2]).sqrt();
    points
        .iter()
        .copied()
        .filter(|p| {
            p.w > 0.0
                && (plane[0] * p.x as f64 + plane[1] * p.y as f64 + plane[2] * p.z as f64 + plane[3]).abs() / n
                    > threshold
        })
        .collect()
}
