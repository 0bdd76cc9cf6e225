//! Soil plane stage: find the dominant plane with RANSAC or the modified
//! Hyun's method (thesis sections 3.3.4-3.3.5) and remove its band.
//!
//! Planes are [a, b, c, d] with a unit normal pointing towards the camera
//! (the origin of the cloud's frame), so d ≥ 0 is the camera's height above
//! the plane. Both methods run on either backend; the CPU path here is the
//! reference, the GPU path ([`gpu`]) runs the same kernels' twins.

pub mod gpu;

use glam::Vec4;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::check;
use crate::columns::{Columns, ValidColumns};
use crate::cpu;
use crate::error::{Error, Result};
use crate::frame::OrganisedCloud;
use crate::layout::{Hypothesis, MhmParams, PlaneFilterParams, RansacParams};

/// Which plane finder: RANSAC (section 3.3.5) or the modified Hyun's method (3.3.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum PlaneMethod {
    /// Batched seeded RANSAC with least-squares refinement.
    Ransac,
    /// The modified Hyun's method: sample-grid normals, the largest parallel group.
    Mhm,
}

/// RANSAC settings (thesis ψ5, ψ6, n4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RansacConfig {
    /// Inlier distance ψ5, metres (default 0.01).
    pub threshold: f32,
    /// Hypotheses n4, all drawn and scored at once (default 1024).
    pub hypotheses: u32,
    /// Points each hypothesis is scored on: a seeded subsample of this many,
    /// or all points when 0 (default 8192).
    pub sample_points: u32,
    /// Least-squares refinement rounds on the winner's inliers (default 3).
    pub refine_rounds: u32,
    /// ψ6: the winner needs at least this fraction of the scored points as inliers (default 0.05).
    pub min_inlier_fraction: f32,
    /// Seed of the counter-based draws (default 1).
    pub seed: u32,
}

impl Default for RansacConfig {
    fn default() -> Self {
        RansacConfig {
            threshold: 0.01,
            hypotheses: 1024,
            sample_points: 8192,
            refine_rounds: 3,
            min_inlier_fraction: 0.05,
            seed: 1,
        }
    }
}

/// Modified Hyun's method settings (thesis α, β, ψ1, ψ2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MhmConfig {
    /// Sample spacing along rows (alpha), pixels (default 16).
    pub alpha: u32,
    /// Sample spacing along columns (beta), pixels (default 16).
    pub beta: u32,
    /// Line-fit window length down a column (k1), pixels (default 32).
    pub window_rows: u32,
    /// Line-fit window length along a row (k2), pixels (default 32).
    pub window_cols: u32,
    /// Fewest valid points per window (default 8).
    pub min_points: u32,
    /// Parallelity ψ1 as the cosine of the largest angle between normals (default cos 10°).
    pub psi1: f32,
    /// Orthogonality ψ2: largest distance of a member from the candidate's plane, metres (default 0.03).
    pub psi2: f32,
    /// Distance at which cloud points count as inliers of the result, metres (default 0.01).
    pub threshold: f32,
    /// Least-squares rounds on the cloud's inliers after the group's plane
    /// (default 3; 0 = the thesis' plane of l_max's samples alone).
    pub refine_rounds: u32,
    /// Points (an even subsample of the cloud) the refinement uses (default 32768).
    pub refine_points: u32,
}

impl Default for MhmConfig {
    fn default() -> Self {
        MhmConfig {
            alpha: 16,
            beta: 16,
            window_rows: 32,
            window_cols: 32,
            min_points: 8,
            psi1: 10f32.to_radians().cos(),
            psi2: 0.03,
            threshold: 0.01,
            refine_rounds: 3,
            refine_points: 32_768,
        }
    }
}

/// The `[soil]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SoilConfig {
    /// The plane finder: "ransac" or "mhm" (default "ransac").
    pub method: PlaneMethod,
    /// RANSAC (thesis psi5, psi6, n4).
    pub ransac: RansacConfig,
    /// The modified Hyun's method (thesis alpha, beta, psi1, psi2).
    pub mhm: MhmConfig,
    /// Soil band removed below the plane, metres (default 0.015: the field
    /// sensor's range σ is about 10 mm at the working range).
    pub band_below: f32,
    /// Soil band removed above the plane, metres (default 0.015).
    pub band_above: f32,
}

impl Default for SoilConfig {
    fn default() -> Self {
        SoilConfig {
            method: PlaneMethod::Ransac,
            ransac: RansacConfig::default(),
            mhm: MhmConfig::default(),
            band_below: 0.015,
            band_above: 0.015,
        }
    }
}

/// Refinement rounds and RANSAC hypotheses beyond these are refused: more
/// buy nothing, and the hypotheses' buffers are sized by the count.
pub const MAX_REFINE_ROUNDS: u32 = 100;
pub const MAX_HYPOTHESES: u32 = 1 << 20;

impl RansacConfig {
    /// Every field in range (section `[soil.ransac]`).
    pub fn validate(&self) -> Result<()> {
        const S: &str = "soil.ransac";
        check::positive(S, "threshold", self.threshold)?;
        check::range(S, "hypotheses", self.hypotheses, 1, MAX_HYPOTHESES)?;
        check::range(S, "refine_rounds", self.refine_rounds, 0, MAX_REFINE_ROUNDS)?;
        check::range(S, "min_inlier_fraction", self.min_inlier_fraction, 0.0, 1.0)
    }
}

impl MhmConfig {
    /// Every field in range (section `[soil.mhm]`).
    pub fn validate(&self) -> Result<()> {
        const S: &str = "soil.mhm";
        check::range(S, "alpha", self.alpha, 1, 4096)?;
        check::range(S, "beta", self.beta, 1, 4096)?;
        check::range(S, "window_rows", self.window_rows, 2, 4096)?;
        check::range(S, "window_cols", self.window_cols, 2, 4096)?;
        check::range(S, "min_points", self.min_points, 2, 1 << 16)?;
        check::range(S, "psi1", self.psi1, 0.0, 1.0)?;
        check::positive(S, "psi2", self.psi2)?;
        check::positive(S, "threshold", self.threshold)?;
        check::range(S, "refine_rounds", self.refine_rounds, 0, MAX_REFINE_ROUNDS)?;
        check::range(S, "refine_points", self.refine_points, 1, u32::MAX)
    }
}

impl SoilConfig {
    /// Every field in range (section `[soil]` and its subsections).
    pub fn validate(&self) -> Result<()> {
        check::non_negative("soil", "band_below", self.band_below)?;
        check::non_negative("soil", "band_above", self.band_above)?;
        self.ransac.validate()?;
        self.mhm.validate()
    }
}

/// What a plane finder found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PlaneFit {
    /// `None`: no plane (too few points, all collinear, or no consensus).
    pub plane: Option<[f64; 4]>,
    /// Cloud points within the threshold of the plane (0 from
    /// [`ransac_columns`] when not asked to count them).
    pub inliers: u64,
    /// RANSAC: the winning hypothesis and its inliers among the scored points.
    pub hypothesis: Option<u32>,
    pub hypothesis_inliers: u32,
    /// MHM: the chosen group l_max and its size.
    pub group: Option<u32>,
    pub group_size: u32,
}

/// The RANSAC uniform for `n` valid points.
pub fn ransac_params(cfg: &RansacConfig, n: usize) -> RansacParams {
    RansacParams {
        n_points: n as u32,
        n_hypotheses: cfg.hypotheses,
        n_samples: cfg.sample_points,
        seed: cfg.seed,
        threshold: cfg.threshold,
        ..Default::default()
    }
}

/// The MHM uniform for a `width x height` cloud.
pub fn mhm_params(cfg: &MhmConfig, width: u32, height: u32) -> MhmParams {
    let (n_cols, n_rows) = cpu::mhm_normals::grid(width, height, cfg.alpha, cfg.beta);
    MhmParams {
        width,
        height,
        alpha: cfg.alpha.max(1),
        beta: cfg.beta.max(1),
        win_rows: cfg.window_rows,
        win_cols: cfg.window_cols,
        min_points: cfg.min_points.max(2),
        n_cols,
        n_rows,
        psi1: cfg.psi1,
        psi2: cfg.psi2,
        _pad0: 0,
    }
}

/// The valid points of a cloud, in order (`plane_filter` in mode 0).
pub fn valid_points(points: &[Vec4]) -> Vec<Vec4> {
    let params = PlaneFilterParams {
        mode: 0,
        n_points: points.len() as u32,
        ..Default::default()
    };
    let (mut out, mut idx) = (Vec::new(), Vec::new());
    cpu::plane_filter::plane_filter(&params, points, &mut out, &mut idx);
    out
}

/// Does the winner have consensus (ψ6)?
pub fn has_consensus(cfg: &RansacConfig, count: u32, scored: u32) -> bool {
    count >= 3 && count as f32 >= cfg.min_inlier_fraction * scored as f32
}

/// Least-squares refinement: `rounds` times, fit the inliers of `plane` and take the fit.
/// Returns the refined plane and its inlier count (`None` when a fit degenerates at once).
/// `moments(h, full)` sums the inliers of `h`; when `full` is false only
/// their count is read (the last call: a backend may count and no more).
pub fn refine(
    cfg: &RansacConfig,
    start: Hypothesis,
    mut moments: impl FnMut(&Hypothesis, bool) -> Result<cpu::plane_fit::MomentSums>,
) -> Result<Option<([f64; 4], u64)>> {
    let mut h = start;
    let mut plane = None;
    for _ in 0..cfg.refine_rounds.max(1) {
        match moments(&h, true)?.solve() {
            Some(p) => {
                plane = Some(p);
                h = Hypothesis::from_plane(p.map(|v| v as f32), cfg.threshold);
            }
            None => break,
        }
    }
    match plane {
        Some(p) => Ok(Some((p, moments(&h, false)?.count))),
        None => Ok(None),
    }
}

/// RANSAC on the CPU backend over the valid points of a cloud.
pub fn ransac_cpu(cfg: &RansacConfig, points: &[Vec4]) -> PlaneFit {
    ransac_with(cfg, points, &mut RansacWork::default())
}

/// The buffers of [`ransac_with`] and [`ransac_columns`], reused frame
/// after frame (allocation-free once they have held the largest cloud).
#[derive(Default)]
pub struct RansacWork {
    /// [`ransac_with`]'s valid points (the cloud stage gives
    /// [`ransac_columns`] its own).
    valid: ValidColumns,
    scratch: RansacScratch,
}

#[derive(Default)]
struct RansacScratch {
    hyps: Vec<Hypothesis>,
    scored: cpu::ransac_score::ScoredPoints,
    counts: Vec<u32>,
    parts: Vec<crate::layout::Moments>,
}

impl RansacWork {
    /// Buffers for clouds of up to `points` points; `columns`: also for
    /// [`ransac_with`]'s valid points.
    pub fn with_capacity(cfg: &RansacConfig, points: usize, columns: bool) -> Self {
        let m = if cfg.sample_points == 0 {
            points
        } else {
            (cfg.sample_points as usize).min(points)
        };
        let mut w = RansacWork {
            valid: ValidColumns::with_capacity(if columns { points } else { 0 }),
            scratch: RansacScratch {
                hyps: Vec::with_capacity(cfg.hypotheses as usize),
                counts: Vec::with_capacity(cfg.hypotheses as usize),
                parts: Vec::with_capacity(points / cpu::plane_fit::CHUNK + 1),
                ..Default::default()
            },
        };
        for v in [
            &mut w.scratch.scored.xs,
            &mut w.scratch.scored.ys,
            &mut w.scratch.scored.zs,
        ] {
            v.reserve(m);
        }
        w
    }
}

/// [`ransac_cpu`] with reusable buffers.
pub fn ransac_with(cfg: &RansacConfig, points: &[Vec4], w: &mut RansacWork) -> PlaneFit {
    w.valid.fill(points);
    ransac_on(cfg, w.valid.view(), &mut w.scratch, true)
}

/// RANSAC over a cloud's valid points given as columns
/// (`CloudStage::cpu_valid`). `count_inliers`: count the cloud's inliers of
/// the result ([`PlaneFit::inliers`], else 0: a pass over the cloud saved
/// where only the plane is needed).
pub fn ransac_columns(cfg: &RansacConfig, cols: Columns<'_>, w: &mut RansacWork, count_inliers: bool) -> PlaneFit {
    ransac_on(cfg, cols, &mut w.scratch, count_inliers)
}

fn ransac_on(cfg: &RansacConfig, cols: Columns<'_>, w: &mut RansacScratch, count_inliers: bool) -> PlaneFit {
    let params = ransac_params(cfg, cols.len());
    if cols.len() < 3 || cfg.hypotheses == 0 {
        return PlaneFit::default();
    }
    // The i-th valid point (i < params.n_points, the columns' length).
    let point = |i: u32| cols.point(i as usize);
    w.hyps.clear();
    w.hyps.resize(cfg.hypotheses as usize, Hypothesis::default());
    cpu::ransac_hypotheses::ransac_hypotheses_of(&params, &point, &mut w.hyps);
    w.scored.gather_of(&params, point);
    let Some((best, count)) = cpu::ransac_score::score_and_select_with(&w.scored, &mut w.counts, &w.hyps) else {
        return PlaneFit::default();
    };
    if !has_consensus(cfg, count, params.scored_points()) {
        return PlaneFit {
            hypothesis: Some(best),
            hypothesis_inliers: count,
            ..Default::default()
        };
    }
    let parts = &mut w.parts;
    let refined = refine(cfg, w.hyps[best as usize], |h, full| {
        Ok(if full {
            cpu::plane_fit::inlier_moments_columns(h, cols, parts)
        } else {
            cpu::plane_fit::MomentSums {
                count: if count_inliers {
                    cpu::plane_fit::inliers_columns(h, cols)
                } else {
                    0
                },
                ..Default::default()
            }
        })
    });
    let (plane, inliers) = match refined {
        Ok(Some((p, n))) => (Some(p), n),
        _ => (None, 0),
    };
    PlaneFit {
        plane,
        inliers,
        hypothesis: Some(best),
        hypothesis_inliers: count,
        ..Default::default()
    }
}

/// The modified Hyun's method on the CPU backend. Needs an organised cloud.
pub fn mhm_cpu(cfg: &MhmConfig, width: u32, height: u32, cloud: &[Vec4]) -> Result<PlaneFit> {
    if width as usize * height as usize != cloud.len() || height < 2 {
        return Err(Error::Frame(format!(
            "MHM needs an organised cloud; got {} points for {width}x{height}",
            cloud.len()
        )));
    }
    let params = mhm_params(cfg, width, height);
    let ns = params.n_samples() as usize;
    let (mut normals, mut samples) = (vec![Vec4::ZERO; ns], vec![Vec4::ZERO; ns]);
    cpu::mhm_normals::mhm_normals(&params, cloud, &mut normals, &mut samples);
    let mut counts = vec![0u32; ns];
    cpu::mhm_group::mhm_group(&params, &normals, &samples, &mut counts);
    Ok(mhm_finish(cfg, &params, &normals, &samples, &counts, cloud))
}

/// MHM after the group counts: l_max, its least-squares plane, the inlier count.
pub fn mhm_finish(
    cfg: &MhmConfig,
    params: &MhmParams,
    normals: &[Vec4],
    samples: &[Vec4],
    counts: &[u32],
    cloud: &[Vec4],
) -> PlaneFit {
    let Some(best) = cpu::mhm_group::select(counts) else {
        return PlaneFit::default();
    };
    let members = cpu::mhm_group::members(params, normals, samples, best);
    let s0 = samples[best as usize];
    let fit = cpu::plane_fit::fit_points(members.iter().map(|&m| samples[m as usize]), [s0.x, s0.y, s0.z]);
    let mut plane = fit.solve();
    // Optional refinement on the cloud's inliers (RANSAC's refinement, applied
    // to MHM's plane), on an even subsample of at most `refine_points` points.
    let stride = (cloud.len() / cfg.refine_points.max(1) as usize).max(1);
    let subsample: Vec<Vec4> = if cfg.refine_rounds > 0 && plane.is_some() {
        cloud.iter().step_by(stride).copied().collect()
    } else {
        Vec::new()
    };
    for _ in 0..cfg.refine_rounds {
        let Some(p) = plane else { break };
        let h = Hypothesis::from_plane(p.map(|v| v as f32), cfg.threshold);
        match cpu::plane_fit::inlier_moments(&h, &subsample).solve() {
            Some(q) => plane = Some(q),
            None => break,
        }
    }
    let inliers = plane.map_or(0, |p| {
        count_inliers(&Hypothesis::from_plane(p.map(|v| v as f32), cfg.threshold), cloud)
    });
    PlaneFit {
        plane,
        inliers,
        group: Some(best),
        group_size: counts[best as usize],
        ..Default::default()
    }
}

/// Valid points of `cloud` that are inliers of `h` (branch-free, vectorised, parallel).
pub fn count_inliers(h: &Hypothesis, cloud: &[Vec4]) -> u64 {
    use rayon::prelude::*;
    let (nx, ny, nz) = (h.n[0], h.n[1], h.n[2]);
    let (px, py, pz) = (h.p0[0], h.p0[1], h.p0[2]);
    cloud
        .par_chunks(16_384)
        .map(|c| {
            let mut k = 0u32;
            for q in c {
                let e = nx * (q.x - px) + ny * (q.y - py) + nz * (q.z - pz);
                k += ((e * e <= h.t2nn) & (q.w > 0.0)) as u32;
            }
            k as u64
        })
        .sum()
}

/// Remove the soil band of `plane` and compact the rest (CPU backend).
pub fn remove_plane_cpu(plane: [f64; 4], below: f32, above: f32, points: &[Vec4]) -> (Vec<Vec4>, Vec<u32>) {
    let params = PlaneFilterParams {
        plane: plane.map(|v| v as f32),
        below,
        above,
        mode: 1,
        n_points: points.len() as u32,
    };
    let (mut out, mut idx) = (Vec::new(), Vec::new());
    cpu::plane_filter::plane_filter(&params, points, &mut out, &mut idx);
    (out, idx)
}

/// Fit the dominant plane of a cloud on a backend.
pub fn fit_plane(backend: &Backend, method: PlaneMethod, cfg: &SoilConfig, cloud: &OrganisedCloud) -> Result<PlaneFit> {
    match (backend, method) {
        (Backend::Cpu, PlaneMethod::Ransac) => Ok(ransac_cpu(&cfg.ransac, &cloud.points)),
        (Backend::Cpu, PlaneMethod::Mhm) => mhm_cpu(&cfg.mhm, cloud.width, cloud.height, &cloud.points),
        (Backend::Gpu(ctx), PlaneMethod::Ransac) => gpu::ransac(ctx, &cfg.ransac, &cloud.points),
        (Backend::Gpu(ctx), PlaneMethod::Mhm) => gpu::mhm(ctx, &cfg.mhm, cloud.width, cloud.height, &cloud.points),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RANSAC on given columns is RANSAC on the cloud they come from (a
    /// tilted plane with objects above it and invalid points, over more
    /// than one run); without the count, the same plane and no count. The
    /// count is the cloud's points within the threshold of the result.
    #[test]
    fn ransac_on_columns_is_ransac_on_the_cloud() {
        let n = 2 * crate::compact::CHUNK + 1000;
        let cloud: Vec<Vec4> = (0..n)
            .map(|i| {
                let (x, y) = ((i % 300) as f32 * 0.004 - 0.6, (i / 300) as f32 * 0.004 - 0.4);
                let noise = ((i * 7919) % 101) as f32 * 1e-4 - 5e-3;
                let above = if (i / 37) % 9 == 0 {
                    0.05 + (i % 13) as f32 * 0.01
                } else {
                    0.0
                };
                let w = if i % 17 == 4 { 0.0 } else { 1.0 };
                Vec4::new(x, y, 1.3 - 0.3 * y + 0.1 * x - above + noise, w)
            })
            .collect();
        let cfg = RansacConfig::default();
        let want = ransac_cpu(&cfg, &cloud);
        let plane = want.plane.expect("a plane");
        let h = Hypothesis::from_plane(plane.map(|v| v as f32), cfg.threshold);
        let inliers = cloud
            .iter()
            .filter(|p| p.w > 0.0 && cpu::ransac_score::test(&h, p.x, p.y, p.z).0)
            .count();
        assert_eq!(want.inliers, inliers as u64);
        assert!(want.inliers > n as u64 / 2, "{want:?}");
        let mut cols = ValidColumns::default();
        cols.fill(&cloud);
        let mut w = RansacWork::with_capacity(&cfg, n, false);
        assert_eq!(ransac_columns(&cfg, cols.view(), &mut w, true), want);
        let plane_only = ransac_columns(&cfg, cols.view(), &mut w, false);
        assert_eq!(plane_only, PlaneFit { inliers: 0, ..want });
    }
}
