//! `eval plane`: the thesis' clutter and camera-angle experiment (section
//! 3.4, lines ~3226-3559, eq. 3.34) on the `lab-sandbox` profile.
//!
//! For each camera angle θ and clutter level Cl, a static camera records
//! `trials` frames of one seeded scene (the thesis recorded a minute per
//! scene); each frame is cropped to the sandbox (as the thesis did) and both
//! methods fit the soil plane. The error of a fit is the RMSE, over a grid
//! of n5 = 500 points spanning the box's (x, y), of the plane's height z
//! against a reference plane — the method's own mean Cl = 0 model, as the
//! thesis did, and the true soil plane, which the thesis could not know. The
//! mean RMSE, its spread σRMSE over the trials, and the mean time per fit
//! are reported for each (method, θ, Cl).

use std::time::Instant;

use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::backend::Backend;
use crate::cloud::CloudStage;
use crate::cloud::{CloudConfig, CropBox};
use crate::error::Result;
use crate::sim::{Profile, Simulator};
use crate::soil::{self, PlaneMethod, SoilConfig};

/// Experiment settings.
#[derive(Clone, Debug)]
pub struct PlaneEval {
    pub angles: Vec<f64>,
    pub clutter: Vec<u32>,
    pub trials: usize,
    pub seed: u64,
    /// Crop box in the bed frame (from the camera's foot): x along, y across, z up.
    pub crop_min: [f32; 3],
    pub crop_max: [f32; 3],
}

impl Default for PlaneEval {
    fn default() -> Self {
        PlaneEval {
            angles: vec![25.0, 35.0, 45.0, 55.0, 65.0],
            clutter: (0..=6).collect(),
            trials: 100,
            seed: 1,
            crop_min: [0.3, -0.3, -0.1],
            crop_max: [2.9, 0.3, 0.6],
        }
    }
}

/// One (method, θ, Cl) row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct PlaneEvalRow {
    pub method: PlaneMethod,
    pub theta_deg: f64,
    pub clutter: u32,
    pub trials: usize,
    /// Fits that found no plane.
    pub no_plane: usize,
    /// Against the method's mean Cl = 0 model (the thesis' measure), metres.
    pub rmse_ref: f64,
    pub sigma_rmse_ref: f64,
    /// Against the true soil plane, metres.
    pub rmse_true: f64,
    pub sigma_rmse_true: f64,
    pub ms_mean: f64,
}

/// A plane in the World frame: z = f(x, y) = -(a x + b y + d) / c.
fn height(p: &[f64; 4], x: f64, y: f64) -> f64 {
    -(p[0] * x + p[1] * y + p[3]) / p[2]
}

fn to_world(p: [f64; 4], r: DMat3, t: DVec3) -> [f64; 4] {
    let n = r * DVec3::new(p[0], p[1], p[2]);
    [n.x, n.y, n.z, p[3] - n.dot(t)]
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Run the experiment; `progress(done, total)` is called after each scene.
pub fn run(e: &PlaneEval, cfg: &SoilConfig, mut progress: impl FnMut(usize, usize)) -> Result<Vec<PlaneEvalRow>> {
    if e.trials == 0 || e.angles.is_empty() || e.clutter.is_empty() {
        return Err(crate::Error::Config(
            "eval plane needs at least one trial, angle and clutter level".into(),
        ));
    }
    if !e.clutter.contains(&0) {
        return Err(crate::Error::Config(
            "eval plane needs clutter level 0: it is the thesis' reference".into(),
        ));
    }
    let methods = [PlaneMethod::Ransac, PlaneMethod::Mhm];
    let mut rows = Vec::new();
    let total = e.angles.len() * e.clutter.len();
    let mut done = 0;
    for &theta in &e.angles {
        // Per method: the fits (World frame) at each clutter level, and times.
        let mut fits: Vec<Vec<Vec<Option<[f64; 4]>>>> = vec![Vec::new(); methods.len()];
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); methods.len()];
        let mut grid = Vec::new();
        for &cl in &e.clutter {
            let profile = Profile::parse(&format!("lab-sandbox:theta={theta},cl={cl}"))?;
            let sim = Simulator::new(profile.clone(), profile.tof(), e.seed, e.trials)?;
            let cam = sim.depth_camera(0);
            let crop = CropBox::from_mount(profile.camera_height as f32, theta as f32, e.crop_min, e.crop_max);
            let cloud_cfg = CloudConfig {
                crop: Some(crop),
                ..Default::default()
            };
            let mut stage = CloudStage::new(&Backend::Cpu, &crate::sim::kinect_v2(), &cloud_cfg)?;
            if grid.is_empty() {
                // n5 = 500: 25 x 20 over the box, World (x, y).
                for i in 0..25 {
                    for j in 0..20 {
                        let x = cam.position.x
                            + e.crop_min[0] as f64
                            + (e.crop_max[0] - e.crop_min[0]) as f64 * i as f64 / 24.0;
                        let y = e.crop_min[1] as f64 + (e.crop_max[1] - e.crop_min[1]) as f64 * j as f64 / 19.0;
                        grid.push((x, y));
                    }
                }
            }
            let mut per_method: Vec<Vec<Option<[f64; 4]>>> = vec![Vec::new(); methods.len()];
            for k in 0..e.trials {
                let cloud = stage.run(&sim.depth_frame(k))?;
                for (mi, &m) in methods.iter().enumerate() {
                    let t0 = Instant::now();
                    let fit = soil::fit_plane(&Backend::Cpu, m, cfg, &cloud)?;
                    times[mi].push(t0.elapsed().as_secs_f64() * 1e3);
                    per_method[mi].push(fit.plane.map(|p| to_world(p, cam.world_from_cam, cam.position)));
                }
            }
            for (mi, f) in per_method.into_iter().enumerate() {
                fits[mi].push(f);
            }
            done += 1;
            progress(done, total);
        }
        for (mi, &m) in methods.iter().enumerate() {
            // The method's reference: the mean Cl = 0 model (normalised to c > 0 first).
            let ref_fits: Vec<[f64; 4]> = fits[mi][e.clutter.iter().position(|&c| c == 0).unwrap_or(0)]
                .iter()
                .flatten()
                .map(|p| p.map(|v| v / p[2].signum()))
                .collect();
            let mut reference = [0.0; 4];
            for p in &ref_fits {
                for i in 0..4 {
                    reference[i] += p[i] / ref_fits.len().max(1) as f64;
                }
            }
            let truth = [0.0, 0.0, 1.0, 0.0];
            let ms = mean_sd(&times[mi]).0;
            for (ci, &cl) in e.clutter.iter().enumerate() {
                let rmse = |p: &[f64; 4], q: &[f64; 4]| {
                    (grid
                        .iter()
                        .map(|&(x, y)| (height(p, x, y) - height(q, x, y)).powi(2))
                        .sum::<f64>()
                        / grid.len() as f64)
                        .sqrt()
                };
                let got: Vec<&[f64; 4]> = fits[mi][ci].iter().flatten().collect();
                let (rr, sr) = mean_sd(&got.iter().map(|p| rmse(p, &reference)).collect::<Vec<_>>());
                let (rt, st) = mean_sd(&got.iter().map(|p| rmse(p, &truth)).collect::<Vec<_>>());
                rows.push(PlaneEvalRow {
                    method: m,
                    theta_deg: theta,
                    clutter: cl,
                    trials: e.trials,
                    no_plane: e.trials - got.len(),
                    rmse_ref: rr,
                    sigma_rmse_ref: sr,
                    rmse_true: rt,
                    sigma_rmse_true: st,
                    ms_mean: ms,
                });
            }
        }
    }
    Ok(rows)
}

/// Figure 3.5's analogue: RMSE (against truth) and σRMSE against Cl, a line
/// per θ, RANSAC solid, MHM dashed.
pub fn plot(path: &std::path::Path, rows: &[PlaneEvalRow]) -> Result<()> {
    use super::plot::{write_panels, Marker, Panel, Series};
    let colors = [
        [200, 0, 0],
        [230, 140, 0],
        [0, 150, 0],
        [0, 90, 220],
        [150, 0, 170],
        [0, 0, 0],
    ];
    let mut angles: Vec<f64> = rows.iter().map(|r| r.theta_deg).collect();
    angles.dedup();
    let series = |f: fn(&PlaneEvalRow) -> f64| {
        let mut out = Vec::new();
        for (ai, &a) in angles.iter().enumerate() {
            for m in [PlaneMethod::Ransac, PlaneMethod::Mhm] {
                out.push(Series {
                    label: format!("{} {a:.0}", if m == PlaneMethod::Ransac { "R" } else { "M" }),
                    color: colors[ai % colors.len()],
                    dashed: m == PlaneMethod::Mhm,
                    marker: Marker::None,
                    no_line: false,
                    points: rows
                        .iter()
                        .filter(|r| r.theta_deg == a && r.method == m)
                        .map(|r| (r.clutter as f64, f(r) * 1000.0))
                        .collect(),
                });
            }
        }
        out
    };
    write_panels(
        path,
        &[
            Panel {
                title: "RMSE VS TRUE PLANE (MM)".into(),
                x_label: "CL".into(),
                y_label: "MM".into(),
                y_max: None,
                series: series(|r| r.rmse_true),
            },
            Panel {
                title: "SIGMA RMSE (MM)".into(),
                x_label: "CL".into(),
                y_label: "MM".into(),
                y_max: None,
                series: series(|r| r.sigma_rmse_true),
            },
        ],
    )
}
