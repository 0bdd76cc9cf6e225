//! `eval ...`: the thesis' experiments on simulated scenes, one file each.

pub mod cp_filter;
pub mod detector;
pub mod failures;
pub mod harvest;
pub mod plane;
pub mod spears;

use super::Ctx;

#[derive(clap::Subcommand)]
pub enum EvalCmd {
    /// Section 4.3.2.2: the detector's precision-recall over C_t and its maximum F1.
    Detector(detector::Args),
    /// Section 5.6: Table 5.5's failure classes (CE1-3, SE1-4) per frame, from the truth.
    Failures(failures::Args),
    /// Section 5.4.2: the field trial, Table 5.4's three perspectives per ground speed.
    Harvest(harvest::Args),
    /// Section 3.5.4: the dowel-grid experiment, before and after the CP filter (Table 3.2).
    CpFilter(cp_filter::Args),
    /// Single-frame spear models on field-nz against truth: base-point and z-height errors.
    Spears(spears::Args),
    /// Section 3.4: plane RMSE against clutter and camera angle, RANSAC and MHM (Table 3.1, Figure 3.5).
    Plane(plane::Args),
}

pub fn run(what: EvalCmd, ctx: &Ctx) -> anyhow::Result<()> {
    match what {
        EvalCmd::Detector(a) => detector::run(a, ctx),
        EvalCmd::Failures(a) => failures::run(a, ctx),
        EvalCmd::Harvest(a) => harvest::run(a, ctx),
        EvalCmd::CpFilter(a) => cp_filter::run(a, ctx),
        EvalCmd::Spears(a) => spears::run(a, ctx),
        EvalCmd::Plane(a) => plane::run(a, ctx),
    }
}
