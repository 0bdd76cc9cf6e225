//! `cluster`: plane removal, then Euclidean clusters (PCL's EuclideanClusterExtraction semantics).

use std::path::PathBuf;

use anyhow::{bail, Context};
use asparagus_vision::cluster::{self, ClusterConfig};
use asparagus_vision::soil::{self, PlaneMethod};
use asparagus_vision::{Backend, BackendChoice};
use serde::Serialize;

use super::{CloudInput, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    src: CloudInput,
    /// The plane removed first: ransac, mhm, none, or given:a,b,c,d.
    #[arg(long, default_value = "ransac")]
    remove_plane: String,
    /// Plane inlier distance, metres: a point is removed when |a x + b y + c z + d| / |(a,b,c)| <= this.
    #[arg(long, default_value_t = 0.01)]
    threshold: f64,
    /// Cluster tolerance kappa_r, metres (default `[cluster] tolerance`, 0.02).
    #[arg(long)]
    tolerance: Option<f32>,
    /// Fewest points of a cluster (default `[cluster] min_size`, 100).
    #[arg(long)]
    min: Option<usize>,
    /// Most points of a cluster (default `[cluster] max_size`, 25000).
    #[arg(long)]
    max: Option<usize>,
    /// cpu, gpu (any adapter) or auto.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendChoice,
    /// Use the kd-tree oracle (the thesis' algorithm) instead of the backend.
    #[arg(long)]
    oracle: bool,
    /// Write the clustered points with a `label` field (1 = the first
    /// cluster of the report, the largest) as binary PCD or PLY, by extension.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Serialize)]
struct ClusterReport {
    input: PathBuf,
    plane: Option<[f64; 4]>,
    points_in: usize,
    points_after_plane: usize,
    clusters: Vec<usize>,
    out: Option<PathBuf>,
    ms: f64,
    backend: &'static str,
    adapter: String,
}

impl Report for ClusterReport {
    fn text(&self) -> String {
        format!(
            "{} points, {} after the plane; clusters {:?} ({:.1} ms)\n",
            self.points_in, self.points_after_plane, self.clusters, self.ms
        )
    }
}

/// `given:a,b,c,d` as a plane.
fn given_plane(g: &str) -> anyhow::Result<[f64; 4]> {
    let v: Vec<f64> = g
        .strip_prefix("given:")
        .with_context(|| format!("--remove-plane {g:?}: expected ransac, mhm, none or given:a,b,c,d"))?
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--remove-plane {g:?}: four numbers expected"))?;
    if v.len() != 4 {
        bail!("--remove-plane {g:?}: four numbers expected");
    }
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if !(v.iter().all(|x| x.is_finite()) && n > 0.0) {
        bail!("--remove-plane {g:?}: a, b, c, d must be finite and (a, b, c) not zero");
    }
    Ok([v[0], v[1], v[2], v[3]])
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let c = &ctx.cfg.cluster;
    let ccfg = ClusterConfig {
        tolerance: a.tolerance.unwrap_or(c.tolerance),
        min_size: a.min.unwrap_or(c.min_size),
        max_size: a.max.unwrap_or(c.max_size),
    };
    ccfg.validate()?;
    if !(a.threshold.is_finite() && a.threshold >= 0.0) {
        bail!(
            "--threshold {}: the plane's inlier distance must be finite and at least 0 m",
            a.threshold
        );
    }
    let backend = Backend::select(a.backend, &ctx.cfg.gpu)?;
    let cloud = a.src.load(&backend, &ctx.cfg)?;
    let valid: Vec<_> = cloud.points.iter().copied().filter(|p| p.w > 0.0).collect();
    let plane = match a.remove_plane.as_str() {
        "none" => None,
        m @ ("ransac" | "mhm") => {
            let mut soil = ctx.cfg.soil.clone();
            soil.ransac.threshold = a.threshold as f32;
            soil.mhm.threshold = a.threshold as f32;
            let method = if m == "ransac" {
                PlaneMethod::Ransac
            } else {
                PlaneMethod::Mhm
            };
            Some(
                soil::fit_plane(&backend, method, &soil, &cloud)?
                    .plane
                    .context("no plane found to remove")?,
            )
        }
        g => Some(given_plane(g)?),
    };
    let rest = match plane {
        Some(p) => cluster::outside_plane(&valid, p, a.threshold),
        None => valid.clone(),
    };
    let t0 = std::time::Instant::now();
    let clusters = if a.oracle {
        asparagus_vision::cpu::cluster::cluster_kdtree(&rest, ccfg.tolerance, ccfg.min_size, ccfg.max_size)
    } else {
        cluster::extract(&backend, &ccfg, &rest)?
    };
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    if let Some(out) = &a.out {
        let labelled: Vec<([f32; 3], u32)> = clusters
            .iter()
            .enumerate()
            .flat_map(|(k, c)| {
                let rest = &rest;
                c.iter().map(move |&i| {
                    let p = rest[i as usize];
                    ([p.x, p.y, p.z], k as u32 + 1)
                })
            })
            .collect();
        asparagus_vision::io::labelled::write_labelled(out, &labelled)?;
    }
    ctx.emit(&ClusterReport {
        out: a.out.clone(),
        input: a.src.input,
        plane,
        points_in: valid.len(),
        points_after_plane: rest.len(),
        clusters: clusters.iter().map(|c| c.len()).collect(),
        ms,
        backend: if a.oracle {
            "cpu (kd-tree oracle)"
        } else {
            backend.name()
        },
        adapter: backend.adapter(),
    })
}
