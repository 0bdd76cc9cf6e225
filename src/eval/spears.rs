//! `eval spears`: base-point and z-height accuracy of single-frame spear
//! models on `field-nz` (issue: isolated, upright spears, noise on), against
//! the simulator's truth. A spear qualifies when it is not paired, hidden,
//! malformed or fallen, leans at most `max_tilt_deg`, stands at least 5 cm,
//! shows at least 30 depth pixels, has no other spear within 0.1 m, has its
//! base and tip at least 5 px inside the depth image. The figures are
//! given for the qualifying spears within `max_range` of the camera along
//! its optical axis and for the whole view; a missed spear counts in them
//! at a capped error ([`MISS_MM`]), not left out.
//!
//! The detector is kept out of this measurement: a perfect one stands in —
//! each spear's depth-image bounding box from the truth, grown by 4 pixels,
//! masks the cloud and tags its points, as the thesis' box mask (section
//! 3.5.2) and the engine's box tags do; soil inside the boxes stays.
//! (`eval harvest` measures with the simulated CNN.)

use serde::Serialize;

use crate::backend::Backend;
use crate::cloud::CloudStage;
use crate::error::Result;
use crate::eval::skipped::Skipped;
use crate::perceive::staged::observe;
use crate::perceive::PerceiveConfig;
use crate::sim::{Profile, Simulator, TofConfig};

/// A spear whose nearest model is this far from its base or farther (or
/// that has no model) is missed (mm): its base error counts as this much,
/// its z-height error as its whole z-height (nothing of it was modelled).
pub const MISS_MM: f64 = 50.0;

/// The figures.
#[derive(Clone, Debug, Serialize)]
pub struct SpearEval {
    pub frames: usize,
    /// Qualifying spears within `max_range` (m) along the optical axis.
    pub max_range: f64,
    pub within: Figures,
    /// Every qualifying spear in view, whatever its range.
    pub whole_view: Figures,
    /// Frames with no soil plane (their spears count as missed).
    pub skipped: Skipped,
    /// Every qualifying spear in view, for the curious.
    pub per_spear: Vec<SpearRecord>,
}

/// Errors over a set of spears, missed ones counted at their cap
/// ([`MISS_MM`]) rather than left out.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Figures {
    pub spears: usize,
    /// Qualifying spears without a model within [`MISS_MM`] of their base.
    pub missed: usize,
    pub missed_share: f64,
    pub base_error_median_mm: f64,
    pub base_error_p95_mm: f64,
    pub z_height_error_median_mm: f64,
    pub z_height_error_p95_mm: f64,
}

impl Figures {
    /// The figures of `records`.
    pub fn of<'a>(records: impl Iterator<Item = &'a SpearRecord>) -> Self {
        let (mut base, mut z, mut missed) = (Vec::new(), Vec::new(), 0);
        for r in records {
            match (r.base_error_mm, r.z_height_error_mm) {
                (Some(b), Some(h)) => {
                    base.push(b);
                    z.push(h.abs());
                }
                _ => {
                    missed += 1;
                    base.push(MISS_MM);
                    z.push(r.z_height * 1e3);
                }
            }
        }
        Figures {
            spears: base.len(),
            missed,
            missed_share: missed as f64 / base.len().max(1) as f64,
            base_error_median_mm: pct(&mut base, 0.5),
            base_error_p95_mm: pct(&mut base, 0.95),
            z_height_error_median_mm: pct(&mut z, 0.5),
            z_height_error_p95_mm: pct(&mut z, 0.95),
        }
    }
}

/// One qualifying spear and what became of it.
#[derive(Clone, Debug, Serialize)]
pub struct SpearRecord {
    pub frame: usize,
    pub label: u16,
    /// Truth base along the optical axis, metres.
    pub range: f64,
    pub z_height: f64,
    pub diameter: f64,
    pub depth_pixels: usize,
    /// Base error, mm (`None`: missed).
    pub base_error_mm: Option<f64>,
    /// Base error split in the camera frame (x, y, z), mm.
    pub base_delta_mm: Option<[f64; 3]>,
    pub z_height_error_mm: Option<f64>,
    /// Modelled minus true length (the register's harvest test reads lengths), mm.
    pub length_error_mm: Option<f64>,
    pub model_points: Option<usize>,
}

/// Invalidate every point outside the truth spears' depth boxes (grown by 4
/// px), and tag the rest with their box, as a detector's boxes are.
pub fn truth_box_mask(frame: &crate::sim::SimFrame, cloud: &mut crate::frame::OrganisedCloud) {
    let spears: std::collections::HashSet<u16> = frame.truth.spears.iter().map(|s| s.label).collect();
    crate::mask::truth_box_tags(&frame.depth_labels, &spears, cloud);
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Run on `frames` frames, 90 frames (0.9 m at 0.3 m/s) apart.
pub fn run(
    cfg: &PerceiveConfig,
    tof: &TofConfig,
    frames: usize,
    seed: u64,
    max_tilt_deg: f64,
    max_range: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<SpearEval> {
    if frames == 0 {
        return Err(crate::Error::Config("eval spears needs at least one frame".into()));
    }
    // A row long enough for every frame (0.9 m apart) plus the view ahead.
    let length = frames as f64 * 0.9 + 4.0;
    let sim = Simulator::new(
        Profile::parse(&format!("field-nz:length={length}"))?,
        tof.clone(),
        seed,
        frames * 90 + 1,
    )?;
    let mut stage = CloudStage::new(&Backend::Cpu, &crate::sim::kinect_v2(), &Default::default())?;
    let mut per_spear = Vec::new();
    let mut skipped = Skipped::default();
    for f in 0..frames {
        progress(f, frames);
        let frame = sim.frame(f * 90);
        let cloud = stage.run(&frame.depth)?;
        let mut masked = cloud.clone();
        truth_box_mask(&frame, &mut masked);
        let (plane, models) = observe(cfg, &Backend::Cpu, &cloud, &masked)?;
        if plane.is_none() {
            skipped.add((f * 90) as u64, "no soil plane");
        }
        let t = &frame.truth;
        let cam = sim.depth_camera(f * 90);
        let (w, h) = (frame.depth.width as f64, frame.depth.height as f64);
        // Fully in view: base and tip project at least 5 px inside the depth image.
        let in_view = |p: [f64; 3]| {
            cam.project(glam::DVec3::from_array(p))
                .is_some_and(|(u, v)| u >= 5.0 && v >= 5.0 && u <= w - 6.0 && v <= h - 6.0)
        };
        for s in &t.spears {
            let isolated = t.spears.iter().all(|o| {
                o.label == s.label || {
                    let d = (0..2)
                        .map(|i| (o.base_world[i] - s.base_world[i]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    d > 0.1
                }
            });
            if s.pair
                || s.hidden
                || s.malformed
                || s.fallen
                || s.tilt_deg > max_tilt_deg
                || s.z_height < 0.05
                || s.depth_pixels < 30
                || !isolated
                || !in_view(s.base_camera)
                || !in_view(s.tip_camera)
            {
                continue;
            }
            let b = s.base_camera;
            let best = models
                .iter()
                .map(|m| ((0..3).map(|i| (m.base[i] - b[i]).powi(2)).sum::<f64>().sqrt(), m))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let mut rec = SpearRecord {
                frame: f * 90,
                label: s.label,
                range: b[2],
                z_height: s.z_height,
                diameter: s.diameter,
                depth_pixels: s.depth_pixels,
                base_error_mm: None,
                base_delta_mm: None,
                z_height_error_mm: None,
                length_error_mm: None,
                model_points: None,
            };
            match best {
                Some((d, m)) if d * 1e3 < MISS_MM => {
                    rec.base_error_mm = Some(d * 1e3);
                    rec.base_delta_mm = Some([0, 1, 2].map(|i| (m.base[i] - b[i]) * 1e3));
                    rec.z_height_error_mm = Some((m.z_height - s.z_height) * 1e3);
                    rec.length_error_mm = Some((m.length - s.length) * 1e3);
                    rec.model_points = Some(m.n_points);
                }
                _ => {}
            }
            per_spear.push(rec);
        }
    }
    Ok(SpearEval {
        frames,
        max_range,
        within: Figures::of(per_spear.iter().filter(|r| r.range <= max_range)),
        whole_view: Figures::of(per_spear.iter()),
        skipped,
        per_spear,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(range: f64, z_height: f64, err: Option<(f64, f64)>) -> SpearRecord {
        SpearRecord {
            frame: 0,
            label: 2,
            range,
            z_height,
            diameter: 0.01,
            depth_pixels: 100,
            base_error_mm: err.map(|e| e.0),
            base_delta_mm: None,
            z_height_error_mm: err.map(|e| e.1),
            length_error_mm: None,
            model_points: None,
        }
    }

    #[test]
    fn missed_spears_count_at_their_cap() {
        // 19 spears modelled with base error k mm and z-height error -k mm, one missed.
        let mut v: Vec<SpearRecord> = (1..=19).map(|k| rec(1.0, 0.3, Some((k as f64, -(k as f64))))).collect();
        v.push(rec(3.0, 0.25, None));
        let all = Figures::of(v.iter());
        assert_eq!((all.spears, all.missed), (20, 1));
        assert!((all.missed_share - 0.05).abs() < 1e-12);
        // Sorted: 1..19, then the cap; p95 is the 19th of 20 (index 18), the median index 10.
        assert_eq!(all.base_error_median_mm, 11.0);
        assert_eq!(all.base_error_p95_mm, 19.0);
        assert_eq!(all.z_height_error_median_mm, 11.0);
        let mut two = v.clone();
        two.push(rec(3.0, 0.25, None));
        let f = Figures::of(two.iter());
        assert_eq!(f.base_error_p95_mm, MISS_MM);
        assert_eq!(f.z_height_error_p95_mm, 250.0);
        // Within a range: the far miss is not among them.
        let near = Figures::of(v.iter().filter(|r| r.range <= 2.0));
        assert_eq!((near.spears, near.missed), (19, 0));
        assert_eq!(near.base_error_p95_mm, 18.0);
        assert!(Figures::of(std::iter::empty()).base_error_median_mm.is_nan());
    }
}
