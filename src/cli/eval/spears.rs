//! `eval spears`: single-frame spear models on `field-nz` against truth.

use asparagus_vision::eval::spears::{self, SpearEval};
use asparagus_vision::perceive::PerceiveConfig;
use asparagus_vision::sim::TofConfig;

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// ToF effects: `default` or `off`, then overrides, e.g. `default:sigma_1m=0.004`.
    #[arg(long, default_value = "default")]
    tof: String,
    /// Frames, 0.9 m of row apart.
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Seed of the row.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Largest lean of a qualifying spear, degrees.
    #[arg(long, default_value_t = 10.0)]
    max_tilt: f64,
    /// Farthest qualifying spear base along the optical axis, metres.
    #[arg(long, default_value_t = 8.0)]
    max_range: f64,
    /// Skip the CP filter.
    #[arg(long)]
    no_cp_filter: bool,
}

impl Report for SpearEval {
    fn text(&self) -> String {
        format!(
            "{} spears in {} frames ({} missed): base error median {:.1} mm, p95 {:.1} mm; z-height error median {:.1} mm, p95 {:.1} mm\n",
            self.spears, self.frames, self.missed, self.base_error_median_mm, self.base_error_p95_mm,
            self.z_height_error_median_mm, self.z_height_error_p95_mm
        )
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let pcfg = PerceiveConfig {
        no_cp_filter: a.no_cp_filter,
        ..ctx.cfg.perceive().for_field()
    };
    let pb = progress::bar(ctx.progress, a.frames as u64, "eval spears: frame");
    let tof = TofConfig::parse(&a.tof)?;
    let r = spears::run(
        &pcfg,
        &tof,
        a.frames,
        a.seed,
        a.max_tilt,
        a.max_range,
        progress::hook(&pb),
    )?;
    pb.finish_and_clear();
    ctx.emit(&r)
}
