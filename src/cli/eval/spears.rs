//! `eval spears`: single-frame spear models on `field-nz` against truth.

use asparagus_vision::eval::spears::{self, Figures, SpearEval, MISS_MM};
use asparagus_vision::perceive::PerceiveConfig;
use asparagus_vision::sim::TofConfig;

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// ToF effects: `default` (the profile's sensor: `field` in the field
    /// profiles, else `lab`), `lab`, `field` or `off`, then overrides, e.g.
    /// `default:sigma_1m=0.004`.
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
        let row = |name: &str, f: &Figures| {
            format!(
                "{name:<22} {:>7} {:>7} {:>12.1} {:>9.1} {:>14.1} {:>11.1}\n",
                f.spears,
                f.missed,
                f.base_error_median_mm,
                f.base_error_p95_mm,
                f.z_height_error_median_mm,
                f.z_height_error_p95_mm
            )
        };
        format!(
            "{} frames; a missed spear (no model within {} mm) counts at base error {} mm and z-height error its z-height\n{:<22} {:>7} {:>7} {:>12} {:>9} {:>14} {:>11}\n{}{}frames with no soil plane: {}\n",
            self.frames,
            MISS_MM,
            MISS_MM,
            "spears",
            "count",
            "missed",
            "base med mm",
            "p95 mm",
            "z-height med mm",
            "p95 mm",
            row(&format!("within {:.1} m", self.max_range), &self.within),
            row("whole view", &self.whole_view),
            self.skipped.summary()
        )
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let pcfg = PerceiveConfig {
        no_cp_filter: a.no_cp_filter,
        ..ctx.cfg.perceive().for_field()
    };
    let pb = progress::bar(ctx.progress, a.frames as u64, "eval spears: frame");
    let tof = TofConfig::parse(&a.tof, &TofConfig::field())?;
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
