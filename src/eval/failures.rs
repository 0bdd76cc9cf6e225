//! `eval failures`: Table 5.5's failure classes (thesis section 5.6, lines
//! ~8140-8470) counted per frame from the simulator's truth. The thesis
//! sorted 138 field frames by eye; here every failed detection of a frame
//! is sorted by rule, in the order the pipeline meets it.
//!
//! A spear counts when it stands (not fallen, z-height at least 5 cm), is
//! not cut by the image's edge and shows at least 30 depth pixels. A failed
//! detection is such a spear with no model within [`super::spears::MISS_MM`]
//! of its base, or a model with no such spear. The frame runs as the engine
//! runs it: the simulated detector's boxes ([`crate::detect::sim`]), warped
//! by the homography, mask the cloud; the stages are the staged CPU path.
//! Which truth object each clustered pixel is comes from the depth labels.
//!
//! Rules for a missed spear, first match:
//! - SE1: the box mask kept under 10 % of its pixels (the CNN missed it);
//! - SE3: the fitted plane lies more than 2 cm off its true base (its foot
//!   went with the soil band);
//! - CE1 / CE2: its pixels went mostly into a cluster of which at least
//!   20 % is another spear's; CE1 when one of the two is hidden behind the
//!   other (frontal occlusion), CE2 otherwise;
//! - CE3: it is malformed, or its pixels went into two clusters or more;
//! - SE2: the mask kept under 70 % of its pixels (a fragment);
//! - Unknown.
//!
//! For a model with no spear of its own, by what its cluster holds:
//! - SE4: mostly a weed, clod or stone's (a false box);
//! - SE3: mostly soil (the plane missed the ground there);
//! - CE1 / CE2: at least 20 % each of two spears' (as above);
//! - CE3: mostly a malformed spear's, or one of several clusters of a spear;
//! - SE2: mostly a spear's whose pixels the mask kept under 70 %;
//! - Unknown.

use std::collections::HashMap;

use serde::Serialize;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::eval::skipped::Skipped;
use crate::eval::spears::MISS_MM;
use crate::mask::{BoxMask, FLYING_BIT};
use crate::perceive::staged::{StagedPipeline, Traced};
use crate::perceive::PerceiveConfig;
use crate::sim::scene::ObjectClass;
use crate::sim::truth::SpearTruth;
use crate::sim::{Profile, Simulator};

/// Table 5.5's classes, in its order.
pub const CLASSES: [&str; 8] = ["CE1", "CE2", "CE3", "SE1", "SE2", "SE3", "SE4", "Unknown"];

/// Table 5.5 (thesis lines ~8390-8411): frequency over 138 frames and the
/// share of observations, %, per class of [`CLASSES`].
pub const THESIS: [(usize, f64); 8] = [
    (13, 7.8),
    (6, 3.6),
    (10, 6.1),
    (53, 32.0),
    (24, 14.5),
    (0, 0.0),
    (4, 2.4),
    (55, 33.0),
];
/// The thesis line each of [`THESIS`]' rows is on.
pub const THESIS_LINES: [u32; 8] = [8395, 8398, 8401, 8403, 8405, 8407, 8409, 8411];

/// A failure class (index into [`CLASSES`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Class {
    Ce1,
    Ce2,
    Ce3,
    Se1,
    Se2,
    Se3,
    Se4,
    Unknown,
}

impl Class {
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One class's row.
#[derive(Clone, Debug, Serialize)]
pub struct ClassRow {
    pub class: &'static str,
    pub count: usize,
    /// Of all failed detections, %.
    pub share: f64,
    pub thesis_count: usize,
    pub thesis_share: f64,
    pub thesis_line: u32,
}

/// The figures.
#[derive(Clone, Debug, Serialize)]
pub struct FailureEval {
    pub frames: usize,
    /// Spears that count, summed over frames.
    pub spears: usize,
    pub models: usize,
    pub missed: usize,
    pub false_models: usize,
    pub classes: Vec<ClassRow>,
    /// Frames with no soil plane (their spears are not sorted).
    pub skipped: Skipped,
}

/// Share of another spear in a cluster that makes it conjoint.
const CONJOINT: f64 = 0.2;

/// What one cluster holds: pixels per truth label.
fn composition(pixels: &[u32], labels: &[u16]) -> HashMap<u16, usize> {
    let mut c = HashMap::new();
    for &p in pixels {
        if let Some(&l) = labels.get(p as usize) {
            *c.entry(l & !FLYING_BIT).or_insert(0) += 1;
        }
    }
    c
}

/// One frame's failed detections, sorted.
pub struct FrameFailures {
    pub spears: usize,
    pub models: usize,
    pub missed: Vec<(u16, Class)>,
    pub false_models: Vec<(usize, Class)>,
}

/// Sort one frame's failures: `spears` the truth of the spears that count,
/// `classes` each object label's class (absent: soil or no return),
/// `labels` the depth labels, `traced` what the stages did.
pub fn sort_frame(
    spears: &[&SpearTruth],
    classes: &HashMap<u16, ObjectClass>,
    labels: &[u16],
    traced: &Traced,
) -> FrameFailures {
    // Per spear: its pixels, those the mask kept, and its pixels per cluster.
    let mut own: HashMap<u16, (usize, usize)> = HashMap::new();
    for (i, &l) in labels.iter().enumerate() {
        let l = l & !FLYING_BIT;
        if let Some(e) = spears
            .iter()
            .find(|s| s.label == l)
            .map(|_| own.entry(l).or_insert((0, 0)))
        {
            e.0 += 1;
            e.1 += traced.kept.get(i).copied().unwrap_or(false) as usize;
        }
    }
    let comps: Vec<HashMap<u16, usize>> = traced.clusters.iter().map(|c| composition(c, labels)).collect();
    let kept_share = |l: u16| own.get(&l).map_or(0.0, |&(n, k)| k as f64 / n.max(1) as f64);
    let spear_of = |l: u16| spears.iter().find(|s| s.label == l).copied();
    let is_spear = |l: u16| matches!(classes.get(&l), Some(ObjectClass::Spear));
    // Clusters holding a spear's pixels (at least 20 % of them each).
    let clusters_of = |l: u16| {
        let n: usize = comps.iter().map(|c| c.get(&l).copied().unwrap_or(0)).sum();
        comps
            .iter()
            .filter(|c| c.get(&l).is_some_and(|&k| k as f64 >= CONJOINT * n as f64))
            .count()
    };
    // Another spear's share of a cluster at least CONJOINT: which one.
    let conjoint = |c: &HashMap<u16, usize>, l: u16| {
        let total: usize = c.values().sum();
        c.iter()
            .filter(|&(&o, &k)| o != l && is_spear(o) && k as f64 >= CONJOINT * total as f64)
            .map(|(&o, _)| o)
            .next()
    };
    let hidden = |a: u16, b: u16| [a, b].iter().any(|&l| spear_of(l).is_some_and(|s| s.hidden));
    // Models matched to spears, nearest pairs first.
    let dist = |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
    let mut pairs = Vec::new();
    for (si, s) in spears.iter().enumerate() {
        for (mi, m) in traced.spears.iter().enumerate() {
            let d = dist(s.base_camera, m.base) * 1e3;
            if d < MISS_MM {
                pairs.push((d, si, mi));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut s_used, mut m_used) = (vec![false; spears.len()], vec![false; traced.spears.len()]);
    for (_, si, mi) in pairs {
        if !s_used[si] && !m_used[mi] {
            s_used[si] = true;
            m_used[mi] = true;
        }
    }
    let plane_off = |s: &SpearTruth| {
        traced.plane.is_some_and(|p| {
            let b = s.base_camera;
            (p[0] * b[0] + p[1] * b[1] + p[2] * b[2] + p[3]).abs() > 0.02
        })
    };
    let mut missed = Vec::new();
    for (si, s) in spears.iter().enumerate() {
        if s_used[si] {
            continue;
        }
        let l = s.label;
        let main = comps
            .iter()
            .filter(|c| c.contains_key(&l))
            .max_by_key(|c| c.get(&l).copied().unwrap_or(0));
        let class = if kept_share(l) < 0.1 {
            Class::Se1
        } else if plane_off(s) {
            Class::Se3
        } else if let Some(o) = main.and_then(|c| conjoint(c, l)) {
            if hidden(l, o) {
                Class::Ce1
            } else {
                Class::Ce2
            }
        } else if s.malformed || clusters_of(l) >= 2 {
            Class::Ce3
        } else if kept_share(l) < 0.7 {
            Class::Se2
        } else {
            Class::Unknown
        };
        missed.push((l, class));
    }
    let mut false_models = Vec::new();
    for (mi, m) in traced.spears.iter().enumerate() {
        if m_used[mi] {
            continue;
        }
        let c = comps.get(m.cluster_id).cloned().unwrap_or_default();
        let major = c.iter().max_by_key(|&(l, &k)| (k, *l)).map(|(&l, _)| l);
        let class = match major.map(|l| (l, classes.get(&l))) {
            Some((_, Some(ObjectClass::Weed | ObjectClass::Clod | ObjectClass::Stone))) => Class::Se4,
            Some((l, Some(ObjectClass::Spear))) => match conjoint(&c, l) {
                Some(o) if hidden(l, o) => Class::Ce1,
                Some(_) => Class::Ce2,
                None if spear_of(l).is_some_and(|s| s.malformed) || clusters_of(l) >= 2 => Class::Ce3,
                None if kept_share(l) < 0.7 => Class::Se2,
                None => Class::Unknown,
            },
            Some((_, None)) => Class::Se3,
            _ => Class::Unknown,
        };
        false_models.push((mi, class));
    }
    FrameFailures {
        spears: spears.len(),
        models: traced.spears.len(),
        missed,
        false_models,
    }
}

/// Run on `frames` frames of `field-nz`, 90 frames (0.9 m at 0.3 m/s,
/// 3 s) apart, as the thesis' frames were at least 1 s apart.
pub fn run(
    cfg: &PerceiveConfig,
    frames: usize,
    seed: u64,
    detector: &str,
    confidence: f32,
    mut progress: impl FnMut(usize, usize),
) -> Result<FailureEval> {
    if frames == 0 || frames > 10_000 {
        return Err(Error::Config("eval failures takes 1 to 10000 frames".into()));
    }
    let length = frames as f64 * 0.9 + 4.0;
    let profile = Profile::parse(&format!("field-nz:length={length}"))?;
    let sim = Simulator::new(profile.clone(), profile.tof(), seed, frames * 90 + 1)?;
    let calib = sim.depth_calibration().clone();
    let mut stage = StagedPipeline::new(&Backend::Cpu, &calib, &Default::default(), cfg.clone())?;
    let mut det = crate::detect::sim::SimDetector::new(detector)?;
    let rgb_of = crate::cpu::mask_warp::rgb_table(&sim.homography, calib.width, calib.height)?;
    let classes: HashMap<u16, ObjectClass> = sim.scene.objects.iter().map(|o| (o.label, o.class)).collect();
    let mut counts = [0usize; 8];
    let (mut n_spears, mut n_models, mut n_missed, mut n_false) = (0, 0, 0, 0);
    let mut skipped = Skipped::default();
    for f in 0..frames {
        progress(f, frames);
        let k = f * 90;
        let frame = sim.frame(k);
        let boxes = crate::detect::sim::detector_boxes(&mut det, &frame, seed, confidence)?;
        let mask = BoxMask::Boxes {
            boxes: &boxes,
            rgb_of: &rgb_of,
            margin: 4.0,
            shift: [0.0; 3],
        };
        let traced = stage.run_traced(&frame.depth, &mask)?;
        if traced.plane.is_none() {
            skipped.add(k as u64, "no soil plane");
            continue;
        }
        let spears: Vec<&SpearTruth> = frame
            .truth
            .spears
            .iter()
            .filter(|s| !s.fallen && !s.truncated && s.z_height >= 0.05 && s.depth_pixels >= 30)
            .collect();
        let ff = sort_frame(&spears, &classes, &frame.depth_labels, &traced);
        n_spears += ff.spears;
        n_models += ff.models;
        n_missed += ff.missed.len();
        n_false += ff.false_models.len();
        for c in ff.missed.iter().map(|m| m.1).chain(ff.false_models.iter().map(|m| m.1)) {
            counts[c.index()] += 1;
        }
    }
    progress(frames, frames);
    let total = counts.iter().sum::<usize>().max(1) as f64;
    let classes = (0..8)
        .map(|i| ClassRow {
            class: CLASSES[i],
            count: counts[i],
            share: 100.0 * counts[i] as f64 / total,
            thesis_count: THESIS[i].0,
            thesis_share: THESIS[i].1,
            thesis_line: THESIS_LINES[i],
        })
        .collect();
    Ok(FailureEval {
        frames,
        spears: n_spears,
        models: n_models,
        missed: n_missed,
        false_models: n_false,
        classes,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spear::{SpearObservation, Widths};

    fn spear(label: u16, z: f64) -> SpearTruth {
        SpearTruth {
            label,
            base_camera: [0.1 * label as f64, 0.0, z],
            z_height: 0.2,
            depth_pixels: 10,
            ..Default::default()
        }
    }

    fn model(at: [f64; 3], cluster_id: usize) -> SpearObservation {
        SpearObservation {
            base: at,
            top: at,
            length: 0.2,
            z_height: 0.2,
            widths: Widths::default(),
            n_points: 10,
            cluster_id,
            bottom: 0.0,
        }
    }

    #[test]
    fn each_class_by_its_rule() {
        // Labels 2..=12 and their pixels, ten each; label 1 is soil, 9 a weed.
        let mut labels = vec![0u16; 130];
        for l in 1..=12u16 {
            for p in 0..10 {
                labels[l as usize * 10 + p] = l;
            }
        }
        labels[125] |= FLYING_BIT;
        let px = |l: u16, n: usize| (0..n).map(move |p| (l as usize * 10 + p) as u32);
        let mut kept = vec![true; 130];
        for p in px(3, 10).chain(px(8, 10).skip(6)) {
            kept[p as usize] = false; // B (3) unseen by the boxes; G (8) 60 % kept
        }
        let mut s: Vec<SpearTruth> = [2, 3, 4, 5, 6, 7, 8, 10, 11, 12]
            .iter()
            .map(|&l| spear(l, 1.0))
            .collect();
        s[4].hidden = true; // E (6) behind F (7)
        s[7].malformed = true; // H (10)
        s[8].base_camera[2] = 1.03; // I (11): 3 cm off the plane
        let far = |c| model([9.0, 9.0, 9.0], c);
        let clusters: Vec<Vec<u32>> = vec![
            px(2, 10).collect(),
            px(4, 10).chain(px(5, 10)).collect(),
            px(6, 5).chain(px(7, 10)).collect(),
            px(8, 6).collect(),
            px(9, 10).collect(),
            px(1, 10).collect(),
            px(10, 10).collect(),
            px(12, 10).collect(),
            px(11, 10).collect(),
        ];
        let traced = Traced {
            plane: Some([0.0, 0.0, 1.0, -1.0]),
            spears: vec![
                model(s[0].base_camera, 0),
                far(1),
                model(s[5].base_camera, 2),
                far(3),
                far(4),
                far(5),
                far(6),
                far(7),
            ],
            clusters,
            kept,
        };
        let mut classes: HashMap<u16, ObjectClass> = (2..=12).map(|l| (l, ObjectClass::Spear)).collect();
        classes.insert(9, ObjectClass::Weed);
        let refs: Vec<&SpearTruth> = s.iter().collect();
        let f = sort_frame(&refs, &classes, &labels, &traced);
        let missed: HashMap<u16, Class> = f.missed.iter().copied().collect();
        assert_eq!(missed.len(), 8, "{missed:?}");
        assert_eq!(missed[&3], Class::Se1);
        assert_eq!((missed[&4], missed[&5]), (Class::Ce2, Class::Ce2));
        assert_eq!(missed[&6], Class::Ce1);
        assert_eq!(missed[&8], Class::Se2);
        assert_eq!(missed[&10], Class::Ce3);
        assert_eq!(missed[&11], Class::Se3);
        assert_eq!(missed[&12], Class::Unknown);
        let wrong: Vec<Class> = f.false_models.iter().map(|m| m.1).collect();
        assert_eq!(
            wrong,
            [
                Class::Ce2,
                Class::Se2,
                Class::Se4,
                Class::Se3,
                Class::Ce3,
                Class::Unknown
            ]
        );
        assert_eq!((f.spears, f.models), (10, 8));
    }

    #[test]
    fn the_thresholds_sit_where_the_rules_say() {
        let labels: Vec<u16> = (0..20).map(|p| if p < 10 { 2 } else { 3 }).collect();
        let classes: HashMap<u16, ObjectClass> = [(2, ObjectClass::Spear), (3, ObjectClass::Spear)].into();
        let s = [spear(2, 1.0), spear(3, 1.0)];
        let run = |kept_a: usize, a: Vec<Vec<u32>>, z: f64| {
            let mut kept = vec![true; 20];
            for k in kept.iter_mut().take(10).skip(kept_a) {
                *k = false;
            }
            let mut s2 = s.clone();
            s2[0].base_camera[2] = z;
            let refs2: Vec<&SpearTruth> = s2.iter().collect();
            let t = Traced {
                plane: Some([0.0, 0.0, 1.0, -1.0]),
                spears: vec![model(s[1].base_camera, 0)],
                clusters: [vec![(10..20).collect()], a].concat(),
                kept,
            };
            let f = sort_frame(&refs2, &classes, &labels, &t);
            f.missed.iter().find(|m| m.0 == 2).map(|m| m.1)
        };
        let one = |r: std::ops::Range<u32>| vec![r.collect::<Vec<u32>>()];
        // Kept 1 of 10 is 10 %: not SE1; none kept is.
        assert_eq!(run(0, vec![], 1.0), Some(Class::Se1));
        assert_eq!(run(1, one(0..1), 1.0), Some(Class::Se2));
        // 7 of 10 kept is not a fragment.
        assert_eq!(run(7, one(0..7), 1.0), Some(Class::Unknown));
        assert_eq!(run(6, one(0..6), 1.0), Some(Class::Se2));
        // The plane 2 cm off is still on the base; beyond is SE3.
        assert_eq!(run(10, one(0..10), 1.0199), Some(Class::Unknown));
        assert_eq!(run(10, one(0..10), 1.021), Some(Class::Se3));
        // Another spear's 2 of 10 pixels (20 %) make a cluster conjoint; 1 of 9 does not.
        assert_eq!(run(10, vec![(0..8).chain(10..12).collect()], 1.0), Some(Class::Ce2));
        assert_eq!(run(10, vec![(0..8).chain(10..11).collect()], 1.0), Some(Class::Unknown));
        // Split in two clusters of at least 20 % each: CE3; a crumb of 1 in 10 is not a cluster of it.
        assert_eq!(run(10, [one(0..8), one(8..10)].concat(), 1.0), Some(Class::Ce3));
        assert_eq!(run(10, [one(0..9), one(9..10)].concat(), 1.0), Some(Class::Unknown));
    }
}
