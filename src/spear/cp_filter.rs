//! The band-wise closest-point (CP) filter, f64 reference (thesis section
//! 3.5.3, eq. 3.35): in each band the pilot point is the one nearest the
//! camera, and a point farther than the threshold from it in the band plane
//! is a flying pixel. Departures from the thesis (a threshold growing with
//! range, suspect bands, the depth trim) are each one field of
//! [`CpFilterConfig`]; `docs/stages.md` gives their measurements.

use glam::{DVec3, Vec4};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::{v3, SpearScratch};
use crate::check;
use crate::error::Result;
use crate::layout::MAX_SHIFT_STEPS;

/// The `[cp_filter]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CpFilterConfig {
    /// Bands per cluster, 1 to 256 (default 10).
    pub bands: usize,
    /// Points farther than this from their band's pilot point, measured in the
    /// band plane (eq. 3.35), are flying pixels, metres (default 0.02).
    pub threshold: f32,
    /// Grow the threshold with the pilot's depth z, as threshold x max(1, z / 1 m),
    /// because ToF range noise grows with range (default true; false: the
    /// thesis' constant threshold).
    pub range_scaled: bool,
    /// A band whose nearest point keeps less than this fraction of it is
    /// suspect, a stray in front of the spear (default 0.5; 0: never, the thesis).
    pub min_support: f32,
    /// A suspect band's pilot is its nearest point within this x the
    /// threshold of the nearest trusted band's pilot, the spear's column
    /// (default 0.5).
    pub gate: f32,
    /// After the pilot's pass, a kept point farther than this x the threshold
    /// from its band's mean depth along the pilot's view goes too (default
    /// 0.5; 0: no trim, the thesis' window alone).
    pub depth_trim: f32,
    /// Mean-shift steps that move each band's window from its pilot back
    /// along the pilot's view to the mean depth of the points inside it, 0
    /// to 4 (default 3; 0: the window stays on the pilot, the thesis).
    pub shift_steps: u32,
}

impl Default for CpFilterConfig {
    fn default() -> Self {
        CpFilterConfig {
            bands: 10,
            threshold: 0.02,
            range_scaled: true,
            min_support: 0.5,
            gate: 0.5,
            depth_trim: 0.5,
            shift_steps: 3,
        }
    }
}

impl CpFilterConfig {
    /// Every field in range (section `[cp_filter]`).
    pub fn validate(&self) -> Result<()> {
        const S: &str = "cp_filter";
        check::range(S, "bands", self.bands, 1, 256)?;
        check::positive(S, "threshold", self.threshold)?;
        check::range(S, "min_support", self.min_support, 0.0, 1.0)?;
        check::non_negative(S, "gate", self.gate)?;
        check::non_negative(S, "depth_trim", self.depth_trim)?;
        check::range(S, "shift_steps", self.shift_steps, 0, MAX_SHIFT_STEPS)
    }

    /// The `cp_filter` kernel's uniform for `n_clusters` clusters of
    /// `n_points` points on `plane`.
    pub fn params(&self, plane: [f64; 4], n_points: usize, n_clusters: usize) -> crate::layout::CpFilterParams {
        crate::layout::CpFilterParams {
            plane: plane.map(|v| v as f32),
            n_points: n_points as u32,
            n_clusters: n_clusters as u32,
            n_bands: self.bands.clamp(1, 256) as u32,
            threshold: self.threshold,
            range_scaled: self.range_scaled as u32,
            min_support: self.min_support,
            gate: self.gate,
            depth_trim: self.depth_trim,
            shift_steps: self.shift_steps.min(MAX_SHIFT_STEPS),
            ..Default::default()
        }
    }

    /// The threshold of a band whose pilot point lies at depth `z`, metres.
    pub fn threshold_at(&self, z: f64) -> f64 {
        let t = self.threshold as f64;
        if self.range_scaled {
            t * z.max(1.0)
        } else {
            t
        }
    }
}

/// The CP filter: the indices of `cluster` that are not flying pixels.
pub fn cp_filter(cfg: &CpFilterConfig, plane: [f64; 4], points: &[Vec4], cluster: &[u32]) -> Vec<u32> {
    let mut kept = Vec::new();
    cp_filter_with(cfg, plane, points, cluster, &mut SpearScratch::default(), &mut kept);
    kept
}

/// [`cp_filter`] into `kept` (cleared first), with reusable scratch.
pub fn cp_filter_with(
    cfg: &CpFilterConfig,
    plane: [f64; 4],
    points: &[Vec4],
    cluster: &[u32],
    scratch: &mut SpearScratch,
    kept: &mut Vec<u32>,
) {
    kept.clear();
    // As the kernel's uniform (`CpFilterConfig::params`): 0 is taken as 1.
    let bands = cfg.bands.clamp(1, 256);
    if scratch.bands_of(&plane, points, cluster, bands).is_none() {
        kept.extend_from_slice(cluster);
        return;
    }
    let n = DVec3::new(plane[0], plane[1], plane[2]);
    // Eq. 3.35 in the band plane: the distance without its part along the soil normal.
    let apart = |a: DVec3, b: DVec3| {
        let d = a - b;
        (d - n * d.dot(n)).length()
    };
    // Pilot point per band: the smallest camera z.
    let mut pilot = [None::<DVec3>; 256];
    for (k, &i) in cluster.iter().enumerate() {
        let p = v3(points[i as usize]);
        let slot = &mut pilot[scratch.band[k] as usize];
        if slot.is_none_or(|q| p.z < q.z) {
            *slot = Some(p);
        }
    }
    // Support: how many of its band the nearest point keeps.
    let (mut total, mut support) = ([0u32; 256], [0u32; 256]);
    for (k, &i) in cluster.iter().enumerate() {
        let b = scratch.band[k] as usize;
        let (p, pp) = (v3(points[i as usize]), pilot[b].unwrap_or_default());
        total[b] += 1;
        support[b] += (apart(p, pp) <= cfg.threshold_at(pp.z)) as u32;
    }
    let trusted = |b: usize| total[b] > 0 && support[b] as f32 >= cfg.min_support * total[b] as f32;
    // Each suspect band's nearest trusted band (above first), found once per band.
    let mut reference = [None::<usize>; 256];
    for (b, r) in reference[..bands].iter_mut().enumerate() {
        if !trusted(b) {
            *r = (1..bands).find_map(|d| {
                if b + d < bands && trusted(b + d) {
                    Some(b + d)
                } else if b >= d && trusted(b - d) {
                    Some(b - d)
                } else {
                    None
                }
            });
        }
    }
    // A suspect band's pilot: the nearest point near its reference band's pilot.
    let mut gated = [None::<DVec3>; 256];
    for (k, &i) in cluster.iter().enumerate() {
        let b = scratch.band[k] as usize;
        let Some(r) = reference[b] else {
            continue;
        };
        let (p, rp) = (v3(points[i as usize]), pilot[r].unwrap_or_default());
        let slot = &mut gated[b];
        if apart(p, rp) <= cfg.gate as f64 * cfg.threshold_at(rp.z) && slot.is_none_or(|q| p.z < q.z) {
            *slot = Some(p);
        }
    }
    let pilot_of = |b: usize| gated[b].or(pilot[b]);
    // Each band's view direction in the band plane, from its pilot.
    let mut view = [(DVec3::ZERO, DVec3::ZERO); 256];
    for (b, v) in view[..bands].iter_mut().enumerate() {
        if let Some(pp) = pilot_of(b) {
            *v = (pp, (pp - n * pp.dot(n)).normalize_or_zero());
        }
    }
    let behind = |k: usize, i: u32| {
        let (pp, v) = view[scratch.band[k] as usize];
        (v3(points[i as usize]) - pp).dot(v)
    };
    // The window: within the threshold of the pilot moved `shift` back along its view.
    let inside = |k: usize, i: u32, shift: &[f64; 256]| {
        let b = scratch.band[k] as usize;
        let (pp, v) = view[b];
        pilot_of(b).is_none_or(|_| apart(v3(points[i as usize]), pp + v * shift[b]) <= cfg.threshold_at(pp.z))
    };
    // Each band's depth sum and count over the points in its window.
    let window_depth = |shift: &[f64; 256]| {
        let mut depth = [(0.0f64, 0u32); 256];
        for (k, &i) in cluster.iter().enumerate() {
            if inside(k, i, shift) {
                let s = &mut depth[scratch.band[k] as usize];
                s.0 += behind(k, i);
                s.1 += 1;
            }
        }
        depth
    };
    // Mean shift: each step moves the window to its points' mean depth.
    let mut shift = [0.0f64; 256];
    for _ in 0..cfg.shift_steps.min(MAX_SHIFT_STEPS) {
        let depth = window_depth(&shift);
        for b in 0..bands {
            if depth[b].1 > 0 {
                shift[b] = depth[b].0 / depth[b].1 as f64;
            }
        }
    }
    // The depth trim: about the mean depth of the final window's points.
    let depth = if cfg.depth_trim > 0.0 {
        window_depth(&shift)
    } else {
        [(0.0, 0); 256]
    };
    kept.extend(cluster.iter().enumerate().filter_map(|(k, &i)| {
        if !inside(k, i, &shift) {
            return None;
        }
        if cfg.depth_trim > 0.0 {
            let b = scratch.band[k] as usize;
            let (sum, count) = depth[b];
            let t = cfg.threshold_at(pilot_of(b).unwrap_or_default().z);
            if (behind(k, i) - sum / count.max(1) as f64).abs() > cfg.depth_trim as f64 * t {
                return None;
            }
        }
        Some(i)
    }));
}

#[cfg(test)]
mod tests {
    use super::super::tests::spear;
    use super::*;

    #[test]
    fn cp_filter_removes_points_smeared_behind() {
        let (pts, plane) = spear(true);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let kept = cp_filter(&CpFilterConfig::default(), plane, &pts, &idx);
        assert!(kept.iter().all(|&i| pts[i as usize].z < 0.92), "flying pixels kept");
        assert_eq!(kept.len(), 40 * 9, "every surface point kept");
    }
}
