//! The simulated detector: the simulator's spear boxes through an error
//! model of the thesis' failure classes (section 5.6, Table 5.5) — misses
//! (SE1, more likely for small spears), partial boxes over only the top of
//! a spear (SE2), false positives on weeds, clods and stones (SE4), and box
//! jitter — with a score per box. Profiles: `perfect` (the truth boxes,
//! score 1) and `thesis`, calibrated so that `eval detector --sim-profile
//! thesis` measures the maximum F1 of the thesis' frcnn_usaNet1 (0.73,
//! line ~5370); `thesis-independent` is `thesis` with every frame's errors
//! drawn afresh (today's ideal field, for comparison).
//!
//! A real CNN misses the same spear again and again (the same leaf over it,
//! the same light): with probability `persistence` a spear's miss and
//! partial-box draws in a frame are its own for the whole row, otherwise
//! the frame's. Each draw stays uniform, so every single frame's error
//! rates, and `eval detector`'s F1, are those without persistence; two
//! frames share a spear's draws with probability `persistence`².

use serde::{Deserialize, Serialize};

use super::{BoxSource, DetBox, TruthBoxes};
use crate::error::{Error, Result};
use crate::frame::RgbFrame;
use crate::rng;
use crate::sim::scene::ObjectClass;
use crate::sim::truth::MIN_BOX_PIXELS;

/// The error model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimDetectorConfig {
    /// Miss probability of a large spear (SE1).
    pub miss: f64,
    /// Extra miss probability of a small spear: `miss_small` x exp(−h / `small_px`), h the box height.
    pub miss_small: f64,
    pub small_px: f64,
    /// Probability that a box covers only the top `partial_fraction` of a spear (SE2).
    pub partial: f64,
    pub partial_fraction: (f64, f64),
    /// Probability of a false positive on each weed, clod or stone in view (SE4).
    pub false_positive: f64,
    /// Box edges move by this fraction of the box size (σ).
    pub jitter: f64,
    /// Scores of boxes on spears: 1 − `spread_tp` · u³; on distractors: 1 − `spread_fp` · u^0.5.
    pub spread_tp: f64,
    pub spread_fp: f64,
    /// Probability that a spear's miss and partial-box draws in a frame are
    /// its own for the row rather than the frame's (0: independent frames).
    pub persistence: f64,
}

impl SimDetectorConfig {
    /// `thesis` or `perfect`.
    pub fn profile(name: &str) -> Result<Self> {
        match name {
            "perfect" => Ok(SimDetectorConfig {
                miss: 0.0,
                miss_small: 0.0,
                small_px: 1.0,
                partial: 0.0,
                partial_fraction: (1.0, 1.0),
                false_positive: 0.0,
                jitter: 0.0,
                spread_tp: 0.0,
                spread_fp: 0.0,
                persistence: 0.0,
            }),
            "thesis" => Ok(SimDetectorConfig::default()),
            "thesis-independent" => Ok(SimDetectorConfig {
                persistence: 0.0,
                ..Default::default()
            }),
            other => Err(Error::Config(format!(
                "simulated detector profile {other:?}: expected thesis, thesis-independent or perfect"
            ))),
        }
    }
}

impl Default for SimDetectorConfig {
    /// The `thesis` profile.
    fn default() -> Self {
        SimDetectorConfig {
            miss: 0.13,
            miss_small: 0.5,
            small_px: 25.0,
            partial: 0.14,
            partial_fraction: (0.3, 0.6),
            false_positive: 0.45,
            jitter: 0.06,
            spread_tp: 0.06,
            spread_fp: 0.3,
            // An assumption: the thesis says the most pronounced spears are
            // the most consistently detected (line ~8010) but gives no rate.
            persistence: 0.7,
        }
    }
}

/// The detector.
pub struct SimDetector {
    pub cfg: SimDetectorConfig,
    pub profile: String,
}

impl SimDetector {
    pub fn new(profile: &str) -> Result<Self> {
        Ok(SimDetector {
            cfg: SimDetectorConfig::profile(profile)?,
            profile: profile.into(),
        })
    }
}

/// A detector's boxes on a simulated frame, above C_t `confidence`, as the
/// inclusive pixel boxes `mask::BoxMask::Boxes` takes.
pub fn detector_boxes(
    det: &mut dyn BoxSource,
    frame: &crate::sim::SimFrame,
    seed: u64,
    confidence: f32,
) -> Result<Vec<glam::Vec4>> {
    let truth = truth_boxes(frame, seed);
    Ok(super::mask_boxes(det.detect(&frame.rgb, Some(&truth))?, confidence))
}

/// The truth a simulated frame offers: spear boxes as the VOC files have them
/// (seen by at least [`MIN_BOX_PIXELS`] RGB pixels) and the distractors' boxes.
pub fn truth_boxes(frame: &crate::sim::SimFrame, seed: u64) -> TruthBoxes {
    truth_boxes_of(&frame.truth, &frame.rgb_labels, frame.rgb.width, seed)
}

/// [`truth_boxes`] from a frame's truth and its RGB label image (`width`
/// pixels a row), as a folder `sim --out` wrote holds them.
pub fn truth_boxes_of(truth: &crate::sim::FrameTruth, rgb_labels: &[u16], width: u32, seed: u64) -> TruthBoxes {
    let spears = truth
        .spears
        .iter()
        .filter(|s| s.rgb_pixels >= MIN_BOX_PIXELS)
        .filter_map(|s| s.rgb_box)
        .collect();
    let distractor: std::collections::HashSet<u16> = truth
        .objects
        .iter()
        .filter(|o| matches!(o.class, ObjectClass::Weed | ObjectClass::Clod | ObjectClass::Stone))
        .map(|o| o.label)
        .collect();
    let spear_ids = truth
        .spears
        .iter()
        .filter(|s| s.rgb_pixels >= MIN_BOX_PIXELS && s.rgb_box.is_some())
        .map(|s| s.label)
        .collect();
    let w = (width as usize).max(1);
    let mut boxes: std::collections::BTreeMap<u16, ([u32; 4], usize)> = Default::default();
    for (i, &l) in rgb_labels.iter().enumerate() {
        if distractor.contains(&l) {
            let (u, v) = ((i % w) as u32, (i / w) as u32);
            let e = boxes.entry(l).or_insert(([u, v, u, v], 0));
            e.0 = [e.0[0].min(u), e.0[1].min(v), e.0[2].max(u), e.0[3].max(v)];
            e.1 += 1;
        }
    }
    TruthBoxes {
        spears,
        distractors: boxes
            .into_values()
            .filter(|(_, n)| *n >= MIN_BOX_PIXELS)
            .map(|(b, _)| b)
            .collect(),
        seed: rng::hash64(seed, truth.frame as u64),
        spear_ids,
        row_seed: rng::hash64(seed, 0x5EED_0FA0_u64),
    }
}

impl BoxSource for SimDetector {
    fn name(&self) -> String {
        format!("sim:{}", self.profile)
    }

    fn detect(&mut self, rgb: &RgbFrame, truth: Option<&TruthBoxes>) -> Result<Vec<DetBox>> {
        let t = truth.ok_or_else(|| Error::Config("the simulated detector needs the simulator's truth".into()))?;
        let c = &self.cfg;
        let u = |stream: u64, k: u64| rng::uniform(t.seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15), k);
        let g = |stream: u64, k: u64| crate::sim::tof::gaussian(t.seed ^ stream.wrapping_mul(0xC2B2_AE3D_27D4_EB4F), k);
        let (w, h) = (rgb.width as f32, rgb.height as f32);
        let jitter = |b: DetBox, k: u64| {
            let (bw, bh) = ((b.x1 - b.x0) as f64, (b.y1 - b.y0) as f64);
            let j = |e: u64, s: f64| (g(10 + e, k) * c.jitter * s) as f32;
            DetBox {
                x0: (b.x0 + j(0, bw)).clamp(0.0, w),
                y0: (b.y0 + j(1, bh)).clamp(0.0, h),
                x1: (b.x1 + j(2, bw)).clamp(0.0, w),
                y1: (b.y1 + j(3, bh)).clamp(0.0, h),
                ..b
            }
        };
        let mut out = Vec::new();
        // A spear's own draw (stream, label) for the row, or the frame's.
        let own = |stream: u64, id: u64| rng::uniform(t.row_seed ^ stream.wrapping_mul(0xD6E8_FEB8_6659_FD93), id);
        for (k, &sb) in t.spears.iter().enumerate() {
            let id = t.spear_ids.get(k).copied();
            let k = k as u64;
            let draw = |stream: u64| match id {
                Some(id) if u(20 + stream, k) < c.persistence => own(stream, id as u64),
                _ => u(stream, k),
            };
            let mut b = DetBox::from_voc(sb, 1.0, 1);
            let height = (b.y1 - b.y0) as f64;
            if draw(1) < c.miss + c.miss_small * (-height / c.small_px).exp() {
                continue; // SE1
            }
            if draw(2) < c.partial {
                // SE2: only the top of the spear (small y is up in the image).
                let f = c.partial_fraction.0 + (c.partial_fraction.1 - c.partial_fraction.0) * u(3, k);
                b.y1 = b.y0 + (height * f) as f32;
            }
            b.score = (1.0 - c.spread_tp * u(4, k).powi(3)) as f32;
            out.push(jitter(b, k));
        }
        for (k, &db) in t.distractors.iter().enumerate() {
            let k = 1_000_000 + k as u64;
            if u(5, k) < c.false_positive {
                let mut b = DetBox::from_voc(db, 1.0, 1);
                b.score = (1.0 - c.spread_fp * u(6, k).sqrt()) as f32;
                out.push(jitter(b, k));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Per spear (400, each 100 px tall) and frame (50), whether the detector missed it.
    fn misses(persistence: f64) -> Vec<Vec<bool>> {
        let mut det = SimDetector {
            cfg: SimDetectorConfig {
                partial: 0.0,
                jitter: 0.0,
                false_positive: 0.0,
                persistence,
                ..Default::default()
            },
            profile: "test".into(),
        };
        let rgb = RgbFrame {
            width: 2000,
            height: 200,
            data: vec![0; 2000 * 200 * 3],
            timestamp: 0.0,
        };
        let n = 400;
        let mut out = vec![vec![false; 50]; n];
        for f in 0..50 {
            let t = TruthBoxes {
                spears: (0..n as u32).map(|k| [k, 0, k, 99]).collect(),
                distractors: vec![],
                seed: rng::hash64(7, f),
                spear_ids: (0..n as u16).collect(),
                row_seed: 99,
            };
            let boxes = det.detect(&rgb, Some(&t)).unwrap();
            for (k, row) in out.iter_mut().enumerate() {
                row[f as usize] = !boxes.iter().any(|b| b.x0 == k as f32);
            }
        }
        out
    }

    fn rates(m: &[Vec<bool>]) -> (f64, f64) {
        let (mut miss, mut pairs, mut both) = (0, 0, 0);
        for row in m {
            miss += row.iter().filter(|&&x| x).count();
            for w in row.windows(2) {
                if w[0] {
                    pairs += 1;
                    both += w[1] as usize;
                }
            }
        }
        (
            miss as f64 / (m.len() * m[0].len()) as f64,
            both as f64 / pairs.max(1) as f64,
        )
    }

    #[test]
    fn persistent_misses_keep_the_single_frame_rate() {
        // Miss probability of a 100 px spear: 0.13 + 0.5 exp(-4) = 0.139.
        let p = 0.13 + 0.5 * (-4.0f64).exp();
        let (rate0, again0) = rates(&misses(0.0));
        let (rate7, again7) = rates(&misses(0.7));
        // 20,000 draws each: a standard error of 0.0025 on the rate.
        assert!((rate0 - p).abs() < 0.012, "{rate0}");
        assert!((rate7 - p).abs() < 0.02, "{rate7}");
        // Missed again in the next frame: p independently, 0.49 + 0.51 p persistent.
        assert!((again0 - p).abs() < 0.03, "{again0}");
        assert!((again7 - (0.49 + 0.51 * p)).abs() < 0.05, "{again7}");
        // Fully persistent: a spear is missed in every frame or in none.
        let all = misses(1.0);
        assert!(all.iter().all(|row| row.iter().all(|&x| x == row[0])));
        assert!(all.iter().any(|row| row[0]) && all.iter().any(|row| !row[0]));
    }
}
