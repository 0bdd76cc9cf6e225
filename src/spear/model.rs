//! Spear models from clusters, f64 reference (thesis section 3.6.1): band
//! centroids q, band widths, the base where the axis meets the soil plane,
//! the top point and the length. `docs/stages.md` gives the measurements
//! behind the departures from the thesis ([`SpearModelConfig`]).

use glam::{DVec3, Vec4};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::{height, v3, SpearObservation, SpearScratch, Widths, MAX_BANDS};
use crate::check;
use crate::error::Result;

/// The `[model]` section: spear models (thesis section 3.6.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SpearModelConfig {
    /// n_m: bisecting planes per cluster, giving n_m - 1 bands, 2 to 17
    /// (default 8; 16 bands is the GPU kernel's limit).
    pub planes: usize,
    /// Clusters whose lowest point is higher than this above the soil are
    /// fragments: joined to the spear they continue (`stack_gap`), else
    /// rejected (the thesis' SE2 remedy, line ~8470), metres (default 0.05).
    pub max_base_height: f32,
    /// Move band centroids from the visible front surface to the axis by
    /// pi/4 of half the cluster's median band width (default true; false:
    /// the thesis' raw centroids).
    pub surface_correction: bool,
    /// Lowest band centroids the base line is fitted through by least
    /// squares, 2 to 16 (default 5; 2 is the thesis' line q1 -> q0).
    pub base_fit_bands: usize,
    /// A base line leaning more than this from the soil normal is noise: the
    /// base drops straight down from the lowest centroid, degrees (default
    /// 30; 90: never, as the thesis).
    pub max_lean_deg: f32,
    /// Prior spread of a spear's lean from the soil normal, degrees: the base
    /// line's slope is a ridge regression with lambda = sigma_c^2 / tan^2(prior)
    /// (default 7; 0 or 90 and more: no prior, plain least squares).
    pub lean_prior_deg: f32,
    /// Range sigma of one point at 1 m, growing as z^1.5, for the prior's
    /// centroid variance, metres (default 0.006: about 10 mm at 1.4 m, the
    /// thesis' "approximately 10mm", line ~2774).
    pub range_sigma_1m: f32,
    /// A fragment (or a model) whose lowest point is at most this far above
    /// the top of a spear below it, and whose axis passes that top within
    /// `stack_offset`, continues that spear: an occluder hid a band of it.
    /// Metres (default 0.08, chosen on seeds 1-5: `docs/experiments.md`,
    /// "Broken spears"; 0: fragments are dropped, as the thesis).
    pub stack_gap: f32,
    /// How far a stacked piece's axis may pass the top of the spear below,
    /// across the soil normal (for a fragment, the mean of that and the
    /// distance between the two bases, where that is less), metres
    /// (default 0.03).
    pub stack_offset: f32,
    /// How far under the top of the spear below a stacked piece's lowest
    /// point may lie (range noise at the cut: about three range sigmas at
    /// 2 m), metres (default 0.05, chosen on eval spears seeds 1-5).
    pub stack_overlap: f32,
}

impl Default for SpearModelConfig {
    fn default() -> Self {
        SpearModelConfig {
            planes: 8,
            max_base_height: 0.05,
            surface_correction: true,
            base_fit_bands: 5,
            max_lean_deg: 30.0,
            lean_prior_deg: 7.0,
            range_sigma_1m: 0.006,
            stack_gap: 0.08,
            stack_offset: 0.03,
            stack_overlap: 0.05,
        }
    }
}

impl SpearModelConfig {
    /// Every field in range (section `[model]`).
    pub fn validate(&self) -> Result<()> {
        const S: &str = "model";
        check::range(S, "planes", self.planes, 2, MAX_BANDS + 1)?;
        check::finite(S, "max_base_height", self.max_base_height)?;
        check::range(S, "base_fit_bands", self.base_fit_bands, 2, MAX_BANDS)?;
        check::range(S, "max_lean_deg", self.max_lean_deg, 0.0, 90.0)?;
        check::range(S, "lean_prior_deg", self.lean_prior_deg, 0.0, 180.0)?;
        check::non_negative(S, "range_sigma_1m", self.range_sigma_1m)?;
        check::range(S, "stack_gap", self.stack_gap, 0.0, 1.0)?;
        check::range(S, "stack_offset", self.stack_offset, 0.0, 0.2)?;
        check::range(S, "stack_overlap", self.stack_overlap, 0.0, 0.2)
    }

    /// A model of a cluster whose lowest point lies higher above the soil
    /// than `max_base_height` (the thesis' SE2 remedy, line ~8470).
    pub fn is_fragment(&self, m: &SpearObservation) -> bool {
        m.bottom > self.max_base_height as f64
    }

    /// The `spear_model` kernel's uniform for `n_clusters` clusters of
    /// `n_points` points on `plane`.
    pub fn params(&self, plane: [f64; 4], n_points: usize, n_clusters: usize) -> crate::layout::SpearModelParams {
        crate::layout::SpearModelParams {
            plane: plane.map(|v| v as f32),
            n_points: n_points as u32,
            n_clusters: n_clusters as u32,
            n_bands: self.planes.saturating_sub(1).clamp(1, 16) as u32,
            surface_correction: self.surface_correction as u32,
            max_base_height: self.max_base_height,
            base_fit_bands: self.base_fit_bands.min(16) as u32,
            max_lean_tan: (self.max_lean_deg.clamp(0.0, 90.0) as f64).to_radians().tan().min(1e30) as f32,
            lean_lambda_1m: self.lean_lambda_1m() as f32,
        }
    }

    /// σ² / tan²(prior) at 1 m and one point per band, m² (0: no prior). The
    /// base line's ridge is this x z³ / n̄.
    pub fn lean_lambda_1m(&self) -> f64 {
        let prior = self.lean_prior_deg as f64;
        let on = prior > 0.0 && prior < 90.0 && self.range_sigma_1m > 0.0;
        if !on {
            return 0.0;
        }
        let s = self.range_sigma_1m as f64;
        s * s / prior.to_radians().tan().powi(2)
    }
}

/// The median of band widths as the kernel picks it: the ⌊n/2⌋-th smallest
/// (the upper median of an even count).
/// At most [`MAX_BANDS`] widths are read; no allocation (the frame path's rule).
pub fn median_width(w: &[f64]) -> f64 {
    let mut a = [0f64; MAX_BANDS];
    let n = w.len().min(MAX_BANDS);
    a[..n].copy_from_slice(&w[..n]);
    let s = &mut a[..n];
    s.sort_unstable_by(f64::total_cmp);
    s.get(n / 2).copied().unwrap_or(0.0)
}

/// The spear model of one cluster (section 3.6.1), `None` for a fragment
/// (lowest point above `max_base_height`) or a flat cluster.
pub fn spear_model(
    cfg: &SpearModelConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    cluster_id: usize,
) -> Option<SpearObservation> {
    spear_model_with(cfg, plane, points, cluster, cluster_id, &mut SpearScratch::default())
        .filter(|m| !cfg.is_fragment(m))
}

/// [`spear_model`] with reusable scratch (allocation-free), fragments
/// included ([`SpearModelConfig::is_fragment`]: the frame joins each to the
/// spear below it or drops it, `spear::stack`).
pub fn spear_model_with(
    cfg: &SpearModelConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    cluster_id: usize,
    scratch: &mut SpearScratch,
) -> Option<SpearObservation> {
    let bands = cfg.planes.saturating_sub(1).clamp(1, MAX_BANDS);
    let (lo, hi) = scratch.bands_of(&plane, points, cluster, bands)?;
    let n = DVec3::new(plane[0], plane[1], plane[2]);
    let mut sums = [(DVec3::ZERO, 0usize); MAX_BANDS];
    for (k, &i) in cluster.iter().enumerate() {
        let s = &mut sums[scratch.band[k] as usize];
        s.0 += v3(points[i as usize]);
        s.1 += 1;
    }
    let mut q = [DVec3::ZERO; MAX_BANDS];
    let mut nq = 0;
    let mut views = [DVec3::ZERO; MAX_BANDS];
    let mut widths = Widths::default();
    for (b, &(sum, count)) in sums[..bands].iter().enumerate() {
        if count == 0 {
            continue;
        }
        let c = sum / count as f64;
        // View direction in the band plane, and the direction across it.
        let view = c - n * c.dot(n);
        let view = if view.length() > 0.0 {
            view.normalize()
        } else {
            DVec3::X
        };
        let across = n.cross(view).normalize();
        let (mut a0, mut a1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (k, &i) in cluster.iter().enumerate() {
            if scratch.band[k] as usize == b {
                let s = v3(points[i as usize]).dot(across);
                a0 = a0.min(s);
                a1 = a1.max(s);
            }
        }
        let w = a1 - a0;
        widths.push(w);
        q[nq] = c;
        views[nq] = view;
        nq += 1;
    }
    if cfg.surface_correction && nq > 0 {
        let r = std::f64::consts::FRAC_PI_4 * median_width(&widths.w[..nq]) / 2.0;
        for (c, v) in q[..nq].iter_mut().zip(&views) {
            *c += *v * r;
        }
    }
    let q = &q[..nq];
    let q0 = *q.first()?;
    // The thesis extends the line q1 → q0 to the soil; `base_fit_bands` > 2
    // fits that line by least squares through the lowest centroids instead.
    let k = cfg.base_fit_bands.clamp(2, q.len().max(2)).min(q.len());
    let base = if k >= 2 {
        let lows = &q[..k];
        let hm = lows.iter().map(|&c| height(&plane, c)).sum::<f64>() / k as f64;
        let cm = lows.iter().copied().sum::<DVec3>() / k as f64;
        let (mut num, mut den) = (DVec3::ZERO, 0.0);
        for c in lows {
            let h = height(&plane, *c);
            num += (*c - cm) * (h - hm);
            den += (h - hm) * (h - hm);
        }
        // The lean prior's ridge (see `SpearModelConfig::lean_prior_deg`).
        let z = q0.z.max(0.0);
        let ridge = cfg.lean_lambda_1m() * z * z * z * nq as f64 / cluster.len().max(1) as f64;
        let slope = num / (den + ridge).max(1e-300);
        // The slope's part across the normal: tan of the lean.
        let lean = (slope - n * slope.dot(n)).length() / slope.dot(n).abs().max(1e-12);
        if den > 1e-12 && lean <= (cfg.max_lean_deg as f64).to_radians().tan() {
            // c(h) = cm + (h - hm) · slope; the base is c(0).
            cm - slope * hm
        } else {
            q0 - n * height(&plane, q0)
        }
    } else {
        q0 - n * height(&plane, q0)
    };
    // Project onto the plane exactly (the fit's c(0) lies on it up to rounding).
    let base = base - n * height(&plane, base);
    let qt = *q.last()?;
    let top = qt + n * (hi - height(&plane, qt));
    // Base to top in a straight line: the polyline through the band
    // centroids (the thesis') zig-zags with their range noise and reads long.
    let length = (top - base).length();
    Some(SpearObservation {
        base: base.to_array(),
        top: top.to_array(),
        length,
        z_height: hi,
        widths,
        n_points: cluster.len(),
        cluster_id,
        bottom: lo,
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::spear;
    use super::*;

    /// The surface correction's one width: the ⌊n/2⌋-th smallest, by sort
    /// here and by rank in the kernel's twin, equal on ties and even counts.
    #[test]
    fn the_median_band_width_is_the_upper_median_in_both_twins() {
        let cases: [&[f64]; 5] = [
            &[3.0, 1.0, 2.0],
            &[4.0, 1.0, 3.0, 2.0],
            &[2.0, 2.0, 1.0, 2.0],
            &[0.5],
            &[],
        ];
        for (w, want) in cases.iter().zip([2.0, 3.0, 2.0, 0.5, 0.0]) {
            assert_eq!(median_width(w), want, "{w:?}");
            let w32: Vec<f32> = w.iter().map(|&x| x as f32).collect();
            assert_eq!(crate::cpu::spear_model::median(&w32) as f64, want, "{w:?}");
        }
        for n in 1..=16u64 {
            let w32: Vec<f32> = (0..n)
                .map(|k| (crate::rng::uniform(n, k) * 8.0).floor() as f32 * 0.002)
                .collect();
            let w: Vec<f64> = w32.iter().map(|&x| x as f64).collect();
            assert_eq!(median_width(&w), crate::cpu::spear_model::median(&w32) as f64, "{w:?}");
        }
    }

    /// The lean prior's ridge, in the f64 model and the kernel's CPU twin
    /// alike. A far upright spear (2.5 m, 4 points a band) whose two lowest
    /// centroids read 15 and 8 mm nearer the camera (range noise): the plain
    /// least-squares line leans towards the camera and puts the base more
    /// than 10 mm off (14 mm); the prior takes a quarter or more off that
    /// (9 mm: the ridge halves the slope here). A near,
    /// well-seen spear (0.8 m, 40 points a band) leaning 20° keeps its lean:
    /// the prior moves its base by less than 0.5 mm.
    #[test]
    fn the_lean_prior_steadies_a_far_spear_and_leaves_a_near_lean_alone() {
        let plane = [0.0, -1.0, 0.0, 0.3];
        let column = |z0: f64, per_band: usize, lean: f64, nearer: &[f64]| {
            let mut pts = Vec::new();
            for k in 0..7 {
                let h = 0.01 + 0.02 * k as f64;
                let dz = nearer.get(k).copied().unwrap_or(0.0);
                for a in 0..per_band {
                    let x = 0.004 * (a as f64 - (per_band - 1) as f64 / 2.0) / per_band as f64 * 4.0;
                    pts.push(Vec4::new(
                        (x + h * lean.tan()) as f32,
                        (0.3 - h) as f32,
                        (z0 - dz) as f32,
                        1.0,
                    ));
                }
            }
            pts
        };
        let free = SpearModelConfig {
            surface_correction: false,
            lean_prior_deg: 90.0,
            range_sigma_1m: 0.004,
            ..Default::default()
        };
        let prior = SpearModelConfig {
            lean_prior_deg: 7.0,
            ..free.clone()
        };
        let want = 0.004f64.powi(2) / 7f64.to_radians().tan().powi(2);
        assert!(
            (prior.lean_lambda_1m() / want - 1.0).abs() < 1e-6,
            "{}",
            prior.lean_lambda_1m()
        );
        assert_eq!(free.lean_lambda_1m(), 0.0);
        let base_of = |cfg: &SpearModelConfig, pts: &[Vec4]| {
            let idx: Vec<u32> = (0..pts.len() as u32).collect();
            let m = spear_model(cfg, plane, pts, &idx, 0).unwrap();
            // The kernel's CPU twin on the same points.
            let labels = vec![0u32; pts.len()];
            let mut out = [crate::layout::SpearOut::default()];
            crate::cpu::spear_model::spear_model(&cfg.params(plane, pts.len(), 1), pts, &labels, &mut out);
            for i in 0..3 {
                assert!(
                    (out[0].base[i] as f64 - m.base[i]).abs() < 1e-4,
                    "twin {:?} / {:?}",
                    out[0].base,
                    m.base
                );
            }
            DVec3::from_array(m.base)
        };
        let far = column(2.5, 4, 0.0, &[0.015, 0.008]);
        let truth = DVec3::new(0.0, 0.3, 2.5);
        let (e_free, e_prior) = (
            (base_of(&free, &far) - truth).length(),
            (base_of(&prior, &far) - truth).length(),
        );
        assert!(e_free > 0.010, "plain line: {e_free}");
        assert!(e_prior < 0.75 * e_free, "prior {e_prior} / plain {e_free}");
        let near = column(0.8, 40, 20f64.to_radians(), &[]);
        let moved = (base_of(&free, &near) - base_of(&prior, &near)).length();
        assert!(moved < 5e-4, "near leaning spear moved {moved}");
    }

    /// A short noisy foot whose centroids lean 60° from the normal: with the
    /// lean limit the base drops straight down from q0; without it and without
    /// the lean prior, the line is extended (the thesis).
    #[test]
    fn implausible_lean_drops_the_base_straight_down() {
        let plane = [0.0, -1.0, 0.0, 0.3];
        let mut pts = Vec::new();
        for k in 0..8 {
            let h = 0.002 + 0.004 * k as f32;
            let x = h * 3f32.sqrt(); // tan 60°
            for a in 0..5 {
                pts.push(Vec4::new(x + 0.001 * a as f32, 0.3 - h, 0.9, 1.0));
            }
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let cfg = SpearModelConfig {
            surface_correction: false,
            ..Default::default()
        };
        let m = spear_model(&cfg, plane, &pts, &idx, 0).unwrap();
        let q0x = 0.002 * 3f64.sqrt() + 0.002;
        assert!((m.base[0] - q0x).abs() < 0.003, "{m:?}");
        let free = SpearModelConfig {
            max_lean_deg: 90.0,
            lean_prior_deg: 90.0,
            ..cfg
        };
        let e = spear_model(&free, plane, &pts, &idx, 0).unwrap();
        assert!(e.base[0] < q0x - 0.001, "extended line {e:?}");
        assert!((e.base[1] - 0.3).abs() < 1e-9 && (m.base[1] - 0.3).abs() < 1e-9);
    }

    /// Range noise that moves whole stretches of an upright spear 8 mm
    /// nearer or farther in turn: the polyline through the band centroids
    /// would zig-zag 2 cm and more long, the length base to top does not.
    #[test]
    fn the_length_is_not_zig_zagged_long_by_range_noise() {
        let (mut pts, plane) = spear(false);
        for (i, p) in pts.iter_mut().enumerate() {
            let row = i / 9;
            p.z += if (row / 5) % 2 == 0 { 0.008 } else { -0.008 };
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let m = spear_model(&SpearModelConfig::default(), plane, &pts, &idx, 0).unwrap();
        assert!((m.z_height - 0.195).abs() < 1e-6, "{m:?}");
        assert!((m.length - 0.195).abs() < 0.003, "{}", m.length);
    }

    #[test]
    fn spear_model_finds_base_top_and_length() {
        let (pts, plane) = spear(false);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let m = spear_model(&SpearModelConfig::default(), plane, &pts, &idx, 0).unwrap();
        assert!(
            (m.base[0]).abs() < 0.002 && (m.base[1] - 0.3).abs() < 1e-6 && (m.base[2] - 0.9).abs() < 0.002,
            "{m:?}"
        );
        assert!((m.z_height - 0.195).abs() < 1e-6, "{m:?}");
        assert!((m.length - 0.195).abs() < 0.005, "{m:?}");
        assert!(m.widths.iter().all(|w| (w - 0.02).abs() < 1e-3), "{m:?}");
        // The thesis' line q1 → q0 finds the same upright base.
        let thesis = SpearModelConfig {
            base_fit_bands: 2,
            max_lean_deg: 90.0,
            ..Default::default()
        };
        let t = spear_model(&thesis, plane, &pts, &idx, 0).unwrap();
        assert!((t.base[0]).abs() < 0.002 && (t.base[2] - 0.9).abs() < 0.002, "{t:?}");
        // A fragment floating above the soil is rejected.
        let high: Vec<u32> = idx.iter().copied().filter(|&i| pts[i as usize].y < 0.2).collect();
        assert!(spear_model(&SpearModelConfig::default(), plane, &pts, &high, 0).is_none());
    }
}
