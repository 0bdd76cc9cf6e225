//! `calibrate homography | hand-eye | encoder`: calibrations from measurements.

use std::path::PathBuf;

use anyhow::Context;
use asparagus_vision::homography;
use asparagus_vision::track::coords::{fit_rigid, rms, BaseLink, CameraMount, Point};
use serde::Serialize;

use super::{read_csv, Ctx, Report};

#[derive(clap::Subcommand)]
pub enum CalibrateCmd {
    /// RGB → depth homography H_p (eqs. 4.7-4.9): normalised DLT then Levenberg-Marquardt,
    /// from a CSV of `rgb_u,rgb_v,depth_u,depth_v` rows (pixels; a header line is allowed).
    Homography {
        /// The CSV of point pairs.
        #[arg(long)]
        pairs: PathBuf,
        /// Write the result here (TOML), e.g. calibration/homography.toml.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Hand-eye A_HE (eqs. 4.11-4.14) from a CSV of `cam_x,cam_y,cam_z,base_x,base_y,base_z` rows
    /// (camera-mount point, base-link point, metres; a header line is allowed).
    HandEye {
        /// The CSV of point pairs.
        #[arg(long)]
        pairs: PathBuf,
        /// Write the transform here (TOML: rotation rows, translation).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Encoder λ (eq. 4.10) from a CSV of `distance_m,counts` rows (a header line is allowed).
    Encoder {
        /// The CSV of distances (metres) and counts.
        #[arg(long)]
        pairs: PathBuf,
    },
}

#[derive(Serialize)]
struct HomographyReport {
    rgb_to_depth: homography::H,
    pairs: usize,
    rmse_px: f64,
}

impl Report for HomographyReport {
    fn text(&self) -> String {
        format!(
            "H_p from {} pairs, reprojection RMSE {:.4} px: {:?}\n",
            self.pairs, self.rmse_px, self.rgb_to_depth
        )
    }
}

#[derive(Serialize)]
struct HandEyeReport {
    rotation_rows: [[f64; 3]; 3],
    translation: [f64; 3],
    pairs: usize,
    rms_m: f64,
}

impl Report for HandEyeReport {
    fn text(&self) -> String {
        format!(
            "A_HE from {} pairs, rms {:.4} mm: R rows {:?}, T {:?}\n",
            self.pairs,
            self.rms_m * 1e3,
            self.rotation_rows,
            self.translation
        )
    }
}

#[derive(Serialize)]
struct EncoderReport {
    lambda_m_per_count: f64,
    pairs: usize,
    rms_m: f64,
}

impl Report for EncoderReport {
    fn text(&self) -> String {
        format!(
            "lambda = {:.9e} m/count from {} pairs (rms {:.4} m)\n",
            self.lambda_m_per_count, self.pairs, self.rms_m
        )
    }
}

pub fn run(what: CalibrateCmd, ctx: &Ctx) -> anyhow::Result<()> {
    match what {
        CalibrateCmd::Homography { pairs, out } => {
            let rows = read_csv(&pairs, 4)?;
            let pp: Vec<homography::Pair> = rows.iter().map(|r| ((r[0], r[1]), (r[2], r[3]))).collect();
            let h = homography::fit(&pp)?;
            let e = homography::rmse(&h, &pp);
            if let Some(o) = &out {
                std::fs::write(o, homography::to_toml(&h, pp.len(), e)).with_context(|| format!("{}", o.display()))?;
            }
            ctx.emit(&HomographyReport {
                rgb_to_depth: h,
                pairs: pp.len(),
                rmse_px: e,
            })
        }
        CalibrateCmd::HandEye { pairs, out } => {
            let rows = read_csv(&pairs, 6)?;
            let cam: Vec<Point<CameraMount>> = rows.iter().map(|r| Point::new(r[0], r[1], r[2])).collect();
            let base: Vec<Point<BaseLink>> = rows.iter().map(|r| Point::new(r[3], r[4], r[5])).collect();
            let t = fit_rigid(&cam, &base)?;
            let e = rms(&t, &cam, &base);
            let rot = t.rotation.transpose().to_cols_array_2d(); // rows
            if let Some(o) = &out {
                let text = format!(
                    "# Hand-eye A_HE (camera mount -> base link), from {} pairs, rms {:.6} m\n[hand_eye]\nrotation_rows = {:?}\ntranslation = {:?}\n",
                    rows.len(), e, rot, t.translation.to_array()
                );
                std::fs::write(o, text).with_context(|| format!("{}", o.display()))?;
            }
            ctx.emit(&HandEyeReport {
                rotation_rows: rot,
                translation: t.translation.to_array(),
                pairs: rows.len(),
                rms_m: e,
            })
        }
        CalibrateCmd::Encoder { pairs } => {
            let v: Vec<(f64, f64)> = read_csv(&pairs, 2)?.into_iter().map(|r| (r[0], r[1])).collect();
            let lambda = asparagus_vision::io::qsb::calibrate_lambda(&v)?;
            let rms = (v.iter().map(|(d, c)| (d - lambda * c).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            ctx.emit(&EncoderReport {
                lambda_m_per_count: lambda,
                pairs: v.len(),
                rms_m: rms,
            })
        }
    }
}
