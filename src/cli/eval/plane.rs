//! `eval plane`: plane RMSE against clutter and camera angle (thesis section 3.4).

use std::path::PathBuf;

use asparagus_vision::eval::plane::{self, PlaneEval, PlaneEvalRow};
use serde::Serialize;

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Trials (frames) per angle and clutter level.
    #[arg(long, default_value_t = 100)]
    trials: usize,
    /// Camera angles, degrees, comma-separated.
    #[arg(long, default_value = "25,35,45,55,65", value_delimiter = ',')]
    angles: Vec<f64>,
    /// Clutter levels Cl, comma-separated.
    #[arg(long, default_value = "0,1,2,3,4,5,6", value_delimiter = ',')]
    clutter: Vec<u32>,
    /// Seed of the scenes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the figure here (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Serialize)]
struct PlaneReport {
    rows: Vec<PlaneEvalRow>,
    plot: Option<PathBuf>,
}

impl Report for PlaneReport {
    fn text(&self) -> String {
        let mut s = format!(
            "{:<7} {:>6} {:>3} {:>7} {:>13} {:>13} {:>14} {:>14} {:>8}\n",
            "method", "theta", "Cl", "trials", "RMSE ref mm", "sRMSE ref mm", "RMSE true mm", "sRMSE true mm", "ms/fit"
        );
        for r in &self.rows {
            s += &format!(
                "{:<7} {:>6.0} {:>3} {:>7} {:>13.2} {:>13.2} {:>14.2} {:>14.2} {:>8.2}{}\n",
                format!("{:?}", r.method).to_lowercase(),
                r.theta_deg,
                r.clutter,
                r.trials,
                r.rmse_ref * 1e3,
                r.sigma_rmse_ref * 1e3,
                r.rmse_true * 1e3,
                r.sigma_rmse_true * 1e3,
                r.ms_mean,
                if r.no_plane > 0 {
                    format!("  ({} no plane)", r.no_plane)
                } else {
                    String::new()
                }
            );
        }
        s
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let e = PlaneEval {
        angles: a.angles,
        clutter: a.clutter,
        trials: a.trials,
        seed: a.seed,
        ..Default::default()
    };
    let pb = progress::bar(ctx.progress, 1, "eval plane: scene");
    let rows = plane::run(&e, &ctx.cfg.soil, progress::hook(&pb))?;
    pb.finish_and_clear();
    if let Some(p) = &a.plot {
        plane::plot(p, &rows)?;
    }
    ctx.emit(&PlaneReport { rows, plot: a.plot })
}
