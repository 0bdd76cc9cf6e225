//! `eval cp-filter`: the dowel-grid experiment (thesis section 3.5.4, Table 3.2).

use asparagus_vision::eval::cp_filter::{self, CpFilterEval};
use asparagus_vision::sim::TofConfig;

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// ToF effects: `default` (the profile's sensor: `field` in the field
    /// profiles, else `lab`), `lab`, `field` or `off`, then overrides, e.g.
    /// `default:sigma_1m=0.004`.
    #[arg(long, default_value = "default")]
    tof: String,
    /// Frames per dowel position (the thesis recorded 20 s of each).
    #[arg(long, default_value_t = 30)]
    frames: usize,
    /// Seed of the first position's scene (position k takes seed + k).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

impl Report for CpFilterEval {
    fn text(&self) -> String {
        let mut s = format!(
            "{:<12} {:<11} {:>15} {:>10} {:>15} {:>17}\n",
            "H gathers", "points", "mu(sigma(H)) mm", "mu(R) mm", "sigma(mu(R)) mm", "|mu(H) - axis| mm"
        );
        for r in &self.rows {
            s += &format!(
                "{:<12} {:<11} {:>15.2} {:>10.2} {:>15.2} {:>17.2}\n",
                r.gathered, r.points, r.spread_mm, r.neighbour_distance_mm, r.neighbour_sigma_mm, r.truth_error_mm
            );
        }
        s += &format!("frames left out: {}\n", self.skipped.summary());
        s
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let c = &ctx.cfg;
    let pb = progress::bar(ctx.progress, 45, "eval cp-filter: position");
    let r = cp_filter::run(
        a.frames,
        a.seed,
        &TofConfig::parse(&a.tof, &TofConfig::lab())?,
        &c.cp_filter,
        &c.model,
        &c.soil,
        progress::hook(&pb),
    )?;
    pb.finish_and_clear();
    ctx.emit(&r)
}
