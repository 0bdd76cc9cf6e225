//! `eval detector`: the detector's precision-recall over C_t and its maximum F1 (thesis 4.3.2.2).

use std::path::PathBuf;

use anyhow::bail;
use asparagus_vision::eval::detector::{self, DetectorEval};

use crate::cli::{progress, Ctx, Report};

#[derive(clap::Args)]
pub struct Args {
    /// Simulated detector profile on simulated field-nz frames: thesis, thesis-independent or perfect.
    #[arg(long)]
    sim_profile: Option<String>,
    /// Simulated frames (0.3 m apart).
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// A folder of RGB PNG images (with --labels and --model).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Their PASCAL VOC XML labels.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// The ONNX model (Faster R-CNN signature).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Minimum IOU of a match.
    #[arg(long, default_value_t = 0.5)]
    min_iou: f64,
    /// Seed of the simulated row.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the PR curve here (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

impl Report for DetectorEval {
    fn text(&self) -> String {
        let mut s = format!(
            "{} on {} images, {} labels, min IOU {}\n{:>6} {:>6} {:>6} {:>6} {:>9} {:>7} {:>6}\n",
            self.detector, self.images, self.labels, self.min_iou, "Ct", "TP", "FP", "FN", "precision", "recall", "F1"
        );
        for p in self
            .curve
            .iter()
            .filter(|p| (p.ct * 100.0).round() as i32 % 10 == 0 || p.ct >= 0.9)
        {
            s += &format!(
                "{:>6.3} {:>6} {:>6} {:>6} {:>9.3} {:>7.3} {:>6.3}\n",
                p.ct, p.tp, p.fp, p.fn_, p.precision, p.recall, p.f1
            );
        }
        let b = &self.best;
        s += &format!(
            "max F1 {:.3} at Ct {:.3} (precision {:.3}, recall {:.3})\n",
            b.f1, b.ct, b.precision, b.recall
        );
        s
    }
}

pub fn run(a: Args, ctx: &Ctx) -> anyhow::Result<()> {
    let e = match (a.sim_profile, a.images, a.labels, a.model) {
        (Some(p), None, None, None) => {
            let pb = progress::bar(ctx.progress, a.frames as u64, "eval detector: frame");
            let e = detector::run_sim(&p, a.frames, a.seed, a.min_iou, progress::hook(&pb))?;
            pb.finish_and_clear();
            e
        }
        (None, Some(i), Some(l), Some(m)) => detector::run_images(&i, &l, &m, a.min_iou)?,
        _ => bail!(
            "eval detector needs either --sim-profile thesis|thesis-independent|perfect, or --images DIR --labels DIR --model M.onnx"
        ),
    };
    if let Some(p) = &a.plot {
        detector::plot(&e, p)?;
    }
    ctx.emit(&e)
}
