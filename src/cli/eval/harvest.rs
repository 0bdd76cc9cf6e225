//! `eval harvest`: the field trial (thesis section 5.4.2), Table 5.4's three
//! perspectives per ground speed.

use std::path::PathBuf;

use asparagus_vision::eval::harvest::{self, table_5_4, Block, HarvestEval, SpeedResult};
use serde::Serialize;

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Ground speeds, m/s, comma-separated.
    #[arg(long, default_value = "0.3,0.5,0.7", value_delimiter = ',')]
    speeds: Vec<f64>,
    /// Test sections per speed (the thesis: two).
    #[arg(long, default_value_t = 6)]
    sections: usize,
    /// Section length, metres.
    #[arg(long, default_value_t = 10.0)]
    length: f64,
    /// Spears are cleared from this many metres before each section (the
    /// thesis' "small zone", line ~7691, so that the arm is idle when the
    /// section begins). Default: the rails' workspace length along the row.
    #[arg(long)]
    cleared: Option<f64>,
    /// More `field-nz` overrides for the rows, e.g. `eligible=0.37,density=10`.
    #[arg(long, default_value = "")]
    row: String,
    /// Camera frame rate, frames/s (the thesis' pipeline delivered fewer than its Kinect's 30).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Target strategy, thesis or lookahead (default: `[arm] strategy`, thesis).
    #[arg(long)]
    strategy: Option<String>,
    /// Detector: thesis, thesis-independent (its errors fresh every frame) or perfect
    /// (simulated boxes through the homography), or truth.
    #[arg(long, default_value = "thesis")]
    detector: String,
    /// C_t for the detector's boxes (where `eval detector --sim-profile thesis` measures its max F1).
    #[arg(long, default_value_t = 0.94)]
    confidence: f32,
    /// Ground speed: constant (each of --speeds), adaptive (the engine
    /// commands it, up to --max-speed, on the rows of the first of --speeds),
    /// or both, comma-separated (default `[ground_speed] control`).
    #[arg(long, value_delimiter = ',')]
    speed_control: Vec<String>,
    /// Top speeds under adaptive control, m/s, comma-separated (default `[ground_speed] max_speed`).
    #[arg(long, value_delimiter = ',')]
    max_speed: Vec<f64>,
    /// Seed of the rows (each section its own row; no two seeds share one).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write recall and precision against speed here (PNG), beside the
    /// thesis' Table 5.4, and the same figures as CSV (the path with `.csv`).
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Serialize)]
struct HarvestReport {
    strategy: String,
    speeds: Vec<SpeedResult>,
    #[serde(skip)]
    detector: String,
    #[serde(skip)]
    confidence: f32,
}

impl Report for HarvestReport {
    fn text(&self) -> String {
        let rows = &self.speeds;
        let mut s = format!(
            "strategy {}; detector {} (C_t {})\n",
            self.strategy, self.detector, self.confidence
        );
        type Pick = fn(&SpeedResult) -> &Block;
        let blocks: [Pick; 3] = [|r| &r.all_detections, |r| &r.targets_only, |r| &r.harvests];
        for ((name, table), f) in table_5_4::PERSPECTIVES.iter().zip(blocks) {
            s += &format!(
                "{name} (fp: of which no spear of their own; thesis: Table 5.4)\n{:>11} {:>8} {:>5} {:>5} {:>5} {:>10} {:>10} {:>8} {:>8}\n",
                "speed m/s", "entries", "tp", "fp", "fn", "(no spear)", "precision", "recall", "thesis"
            );
            for r in rows {
                let b = f(r);
                let th = table_5_4::at(table, r.speed)
                    .filter(|_| r.control == "constant")
                    .map_or("-".to_string(), |t| format!("{:.3}/{:.3}", t.2, t.3));
                s += &format!(
                    "{:>11} {:>8} {:>5} {:>5} {:>5} {:>10} {:>10.3} {:>8.3} {:>8}\n",
                    row_label(r),
                    b.entries,
                    b.tp,
                    b.fp,
                    b.fn_,
                    b.unmatched,
                    b.precision,
                    b.recall,
                    th
                );
            }
        }
        s += &format!(
            "{:>11} {:>9} {:>10} {:>7} {:>9} {:>14} {:>16} {:>8} {:>6} {:>12} {:>12}\n",
            "speed m/s",
            "control",
            "mean m/s",
            "spears",
            "eligible",
            "base err mm",
            "frames/spear",
            "targets",
            "grips",
            "harvested/m",
            "harvested/h"
        );
        for r in rows {
            s += &format!(
                "{:>11} {:>9} {:>10.3} {:>7} {:>9} {:>14.1} {:>16.1} {:>8} {:>6} {:>12.2} {:>12.0}\n",
                row_label(r),
                r.control,
                r.mean_speed,
                r.spears,
                r.eligible,
                r.base_error_median_mm,
                r.frames_per_spear,
                r.targets,
                r.grips,
                r.harvested_per_m,
                r.harvested_per_hour
            );
        }
        s += "No spear of their own (false positives above):\n";
        s += &format!(
            "{:>11} {:>8} {:>10} {:>12} {:>7} {:>7}\n",
            "speed m/s", "phantom", "duplicate", "harvestable", "empty", "repeat"
        );
        s += &format!(
            "{:>11} {:>8} {:>10} {:>12} {:>7} {:>7}\n",
            "", "entries", "entries", "of these", "grips", "grips"
        );
        for r in rows {
            let u = &r.unmatched;
            s += &format!(
                "{:>11} {:>8} {:>10} {:>12} {:>7} {:>7}\n",
                row_label(r),
                u.phantom_entries,
                u.duplicate_entries,
                u.harvestable,
                u.empty_grips,
                u.repeat_grips
            );
        }
        for r in rows {
            s += &format!("{} m/s: frames dropped: {}\n", row_label(r), r.skipped.summary());
        }
        for r in rows {
            let u = &r.undetected_eligible;
            s += &format!(
                "{} m/s: eligible spears never detected: {} in pairs (CE2), {} hidden (CE1), {} malformed (CE3), {} other\n",
                row_label(r), u.pair, u.hidden, u.malformed, u.other
            );
        }
        for r in rows {
            let l = &r.lost_eligible;
            s += &format!(
                "{} m/s: eligible spears not harvested: {} undetected, {} classified short, {} targets the arm did not go for, {} grips beside them\n",
                row_label(r), l.undetected, l.classified_short, l.not_attempted, l.missed
            );
        }
        s
    }
}

/// A row's speed: the constant speed, or "<=V" for a regulated run up to V.
fn row_label(r: &SpeedResult) -> String {
    if r.control == "adaptive" {
        format!("<={:.1}", r.speed)
    } else {
        format!("{:.1}", r.speed)
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let mut cfg = ctx.cfg.clone();
    if let Some(s) = &a.strategy {
        cfg.arm.strategy = s.parse().map_err(anyhow::Error::msg)?;
    }
    let strategy = serde_json::to_value(cfg.arm.strategy)?
        .as_str()
        .unwrap_or("?")
        .to_string();
    use asparagus_vision::track::ground_speed::SpeedControl;
    let controls: Vec<SpeedControl> = if a.speed_control.is_empty() {
        vec![cfg.ground_speed.control]
    } else {
        a.speed_control
            .iter()
            .map(|c| c.parse())
            .collect::<Result<_, String>>()
            .map_err(anyhow::Error::msg)?
    };
    let adaptive = if controls.contains(&SpeedControl::Adaptive) {
        if a.max_speed.is_empty() {
            vec![cfg.ground_speed.max_speed]
        } else {
            a.max_speed
        }
    } else if a.max_speed.is_empty() {
        Vec::new()
    } else {
        anyhow::bail!("--max-speed is the top speed of --speed-control adaptive")
    };
    // The regulated runs take the rows of the first constant speed (run or not).
    let speeds = if controls.contains(&SpeedControl::Constant) {
        a.speeds
    } else {
        Vec::new()
    };
    let e = HarvestEval {
        speeds,
        adaptive,
        sections: a.sections,
        section_length: a.length,
        cleared: a.cleared,
        row: a.row,
        fps: a.fps,
        seed: a.seed,
        detector: a.detector.clone(),
        confidence: a.confidence,
    };
    let pb = progress::bar(
        ctx.progress,
        ((e.speeds.len() + e.adaptive.len()) * e.sections) as u64,
        "eval harvest: section",
    );
    let rows = harvest::run(&e, &cfg.engine(), progress::hook(&pb))?;
    pb.finish_and_clear();
    if let Some(p) = &a.plot {
        harvest::plot(&rows, p)?;
        let csv = p.with_extension("csv");
        std::fs::write(&csv, harvest::csv(&rows)).map_err(|e| anyhow::anyhow!("{}: {e}", csv.display()))?;
    }
    ctx.emit(&HarvestReport {
        strategy,
        speeds: rows,
        detector: a.detector,
        confidence: a.confidence,
    })
}
