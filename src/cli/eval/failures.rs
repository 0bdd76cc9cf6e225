//! `eval failures`: Table 5.5's failure classes from the simulator's truth.

use asparagus_vision::eval::failures::{self, FailureEval};

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Frames, 0.9 m of row apart (the thesis sorted 138).
    #[arg(long, default_value_t = 138)]
    frames: usize,
    /// Seed of the row.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The simulated detector's profile (thesis, thesis-independent, perfect).
    #[arg(long, default_value = "thesis")]
    detector: String,
    /// C_t for its boxes.
    #[arg(long, default_value_t = 0.94)]
    confidence: f32,
}

impl Report for FailureEval {
    fn text(&self) -> String {
        let mut s = format!(
            "{} frames: {} spears, {} models; failed detections: {} spears missed, {} models with no spear of their own\n{:<8} {:>7} {:>8} {:>14} {:>14} {:>12}\n",
            self.frames,
            self.spears,
            self.models,
            self.missed,
            self.false_models,
            "class",
            "count",
            "share %",
            "thesis count",
            "thesis share %",
            "thesis line"
        );
        for r in &self.classes {
            s += &format!(
                "{:<8} {:>7} {:>8.1} {:>14} {:>14.1} {:>12}\n",
                r.class, r.count, r.share, r.thesis_count, r.thesis_share, r.thesis_line
            );
        }
        s += &format!("frames left out: {}\n", self.skipped.summary());
        s
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let pb = progress::bar(ctx.progress, a.frames as u64, "eval failures: frame");
    let r = failures::run(
        &ctx.cfg.engine().perceive,
        a.frames,
        a.seed,
        &a.detector,
        a.confidence,
        progress::hook(&pb),
    )?;
    pb.finish_and_clear();
    ctx.emit(&r)
}
