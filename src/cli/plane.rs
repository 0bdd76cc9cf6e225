//! `plane`: the dominant plane of a cloud (PCD) or a depth image, by RANSAC or MHM.

use std::path::PathBuf;

use asparagus_vision::soil::{self, PlaneMethod};
use asparagus_vision::{Backend, BackendChoice};
use serde::Serialize;

use super::{CloudInput, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    src: CloudInput,
    /// ransac or mhm.
    #[arg(long, value_enum, default_value = "ransac")]
    method: PlaneMethod,
    /// Inlier distance, metres (RANSAC psi5; MHM's inlier count; default `[soil.ransac] threshold`, 0.01).
    #[arg(long)]
    threshold: Option<f32>,
    /// RANSAC hypotheses (default `[soil.ransac] hypotheses`, 1024).
    #[arg(long)]
    iterations: Option<u32>,
    /// Seed of RANSAC's draws (default `[soil.ransac] seed`, 1).
    #[arg(long)]
    seed: Option<u32>,
    /// cpu, gpu (any adapter) or auto.
    #[arg(long, value_enum, default_value = "cpu")]
    backend: BackendChoice,
}

#[derive(Serialize)]
struct PlaneReport {
    input: PathBuf,
    method: PlaneMethod,
    plane: Option<[f64; 4]>,
    inliers: u64,
    points: usize,
    hypothesis: Option<u32>,
    group_size: u32,
    ms: f64,
    backend: &'static str,
    adapter: String,
    convention: &'static str,
}

impl Report for PlaneReport {
    fn text(&self) -> String {
        match self.plane {
            Some(p) => format!(
                "plane {:.5} {:.5} {:.5} {:.5}  inliers {} of {}  ({:.1} ms, {} on {})\n",
                p[0], p[1], p[2], p[3], self.inliers, self.points, self.ms, self.backend, self.adapter
            ),
            None => format!("no plane ({} valid points)\n", self.points),
        }
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let mut soil = ctx.cfg.soil.clone();
    if let Some(t) = a.threshold {
        soil.ransac.threshold = t;
        soil.mhm.threshold = t;
    }
    soil.ransac.hypotheses = a.iterations.unwrap_or(soil.ransac.hypotheses);
    soil.ransac.seed = a.seed.unwrap_or(soil.ransac.seed);
    soil.validate()?;
    let backend = Backend::select(a.backend, &ctx.cfg.gpu)?;
    let cloud = a.src.load(&backend, &ctx.cfg)?;
    let t0 = std::time::Instant::now();
    let fit = soil::fit_plane(&backend, a.method, &soil, &cloud)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    ctx.emit(&PlaneReport {
        input: a.src.input,
        method: a.method,
        plane: fit.plane,
        inliers: fit.inliers,
        points: cloud.valid_count(),
        hypothesis: fit.hypothesis,
        group_size: fit.group_size,
        ms,
        backend: backend.name(),
        adapter: backend.adapter(),
        convention: "a x + b y + c z + d = 0, unit normal towards the sensor origin (d >= 0)",
    })
}
