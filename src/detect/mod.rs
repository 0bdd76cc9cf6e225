//! Non-asparagus point removal, the detector half (thesis sections 3.5.1,
//! 4.3.2): boxes from a [`BoxSource`] — a Faster R-CNN through ONNX Runtime
//! ([`onnx::OnnxDetector`]), the simulator's truth through an error model
//! ([`sim::SimDetector`]), or [`NoFilter`] — and the thesis' detector
//! evaluation (section 4.3.2.2): IOU (eq. 4.3) with a minimum overlap, the
//! voting matcher of steps 1-4, TP/FP/FN, precision and recall (eqs. 4.1,
//! 4.2) over the confidence threshold C_t, and the maximum F1 (eq. 4.4).
//! The boxes then mask the depth image through the homography (the
//! `mask_warp` kernel).

pub mod onnx;
pub mod sim;
pub mod worker;

use serde::Serialize;

use crate::error::Result;
use crate::frame::RgbFrame;

/// A box in RGB pixel coordinates (continuous: a pixel (u, v) covers
/// [u, u + 1) x [v, v + 1)), with the detector's score and class.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DetBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
    pub score: f32,
    pub class: i64,
}

impl DetBox {
    /// A VOC box (inclusive pixel indices) as a continuous box.
    pub fn from_voc(b: [u32; 4], score: f32, class: i64) -> Self {
        DetBox {
            x0: b[0] as f32,
            y0: b[1] as f32,
            x1: b[2] as f32 + 1.0,
            y1: b[3] as f32 + 1.0,
            score,
            class,
        }
    }

    pub fn area(&self) -> f64 {
        ((self.x1 - self.x0).max(0.0) as f64) * ((self.y1 - self.y0).max(0.0) as f64)
    }

    /// |A ∩ B| / min(|A|, |B|): how much of the smaller box the other covers.
    pub fn overlap_of_smaller(&self, o: &DetBox) -> f64 {
        let iw = (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0) as f64;
        let ih = (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0) as f64;
        let small = self.area().min(o.area());
        if small > 0.0 {
            iw * ih / small
        } else {
            0.0
        }
    }

    /// Eq. 4.3: |A ∩ B| / |A ∪ B| (0 for empty boxes).
    pub fn iou(&self, o: &DetBox) -> f64 {
        let iw = (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0) as f64;
        let ih = (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0) as f64;
        let inter = iw * ih;
        let union = self.area() + o.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// What a detector may use besides the image: the simulator's truth.
#[derive(Clone, Debug, Default)]
pub struct TruthBoxes {
    /// Spear boxes (VOC: inclusive pixel indices).
    pub spears: Vec<[u32; 4]>,
    /// Weeds, clods and stones in view: where false positives come from.
    pub distractors: Vec<[u32; 4]>,
    /// A per-frame seed for the error model.
    pub seed: u64,
    /// Each spear box's instance label (stable from frame to frame), and a
    /// per-row seed: what the error model keeps of a spear across frames.
    pub spear_ids: Vec<u16>,
    pub row_seed: u64,
}

/// Anything that turns an RGB frame into boxes.
pub trait BoxSource {
    fn name(&self) -> String;
    /// Boxes of spears in `rgb`; `truth` is only used by the simulated detector.
    fn detect(&mut self, rgb: &RgbFrame, truth: Option<&TruthBoxes>) -> Result<Vec<DetBox>>;
}

/// Every pixel passes (no detector).
pub struct NoFilter;

impl BoxSource for NoFilter {
    fn name(&self) -> String {
        "none".into()
    }
    fn detect(&mut self, rgb: &RgbFrame, _: Option<&TruthBoxes>) -> Result<Vec<DetBox>> {
        Ok(vec![DetBox {
            x0: 0.0,
            y0: 0.0,
            x1: rgb.width as f32,
            y1: rgb.height as f32,
            score: 1.0,
            class: 1,
        }])
    }
}

/// TP, FP and FN of one image at one C_t (and the matched pairs).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Matched {
    pub tp: usize,
    pub fp: usize,
    pub fn_: usize,
    /// (box index, label index) pairs.
    pub pairs: Vec<(usize, usize)>,
}

/// The thesis' matcher (section 4.3.2.2, steps 1-4). Boxes with a score
/// higher than `ct` take part. 1: each box lists (IOU, label) for every
/// label, IOUs below `min_iou` set to zero, sorted by IOU descending. 2: each
/// box votes for the first label in its list with a non-zero IOU. 3: each
/// label voted for selects, of its voters, the box with the highest IOU
/// (ties: the lower index); its other voters are rejected by it (their IOU
/// for it set to zero) and a label that has selected takes no more votes.
/// 4: repeat until no box has a non-zero IOU left or every box is selected.
/// Selected boxes are TP, the other boxes FP, labels without a box FN.
pub fn match_boxes(dets: &[DetBox], labels: &[DetBox], ct: f32, min_iou: f64) -> Matched {
    let active: Vec<usize> = (0..dets.len()).filter(|&i| dets[i].score > ct).collect();
    // Step 1.
    let mut lists: Vec<Vec<(f64, usize)>> = active
        .iter()
        .map(|&i| {
            let mut l: Vec<(f64, usize)> = labels
                .iter()
                .enumerate()
                .map(|(t, lb)| {
                    let v = dets[i].iou(lb);
                    (if v < min_iou { 0.0 } else { v }, t)
                })
                .collect();
            l.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            l
        })
        .collect();
    let mut selected = vec![None; active.len()];
    let mut taken = vec![false; labels.len()];
    loop {
        // Step 2: votes (box k → label t with its IOU).
        let mut votes: Vec<(usize, usize, f64)> = Vec::new();
        for (k, l) in lists.iter().enumerate() {
            if selected[k].is_some() {
                continue;
            }
            if let Some(&(v, t)) = l.iter().find(|(v, t)| *v > 0.0 && !taken[*t]) {
                votes.push((k, t, v));
            }
        }
        if votes.is_empty() {
            break;
        }
        // Step 3.
        let mut by_label: std::collections::BTreeMap<usize, Vec<(usize, f64)>> = Default::default();
        for &(k, t, v) in &votes {
            by_label.entry(t).or_default().push((k, v));
        }
        for (t, voters) in by_label {
            let &(best, _) = voters
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                .expect("a label with votes"); // ok: by_label only holds labels that got a vote
            selected[best] = Some(t);
            taken[t] = true;
            for &(k, _) in &voters {
                if k != best {
                    for e in lists[k].iter_mut().filter(|e| e.1 == t) {
                        e.0 = 0.0;
                    }
                }
            }
        }
        // Step 4: until every box is selected or has nothing left.
        if selected.iter().all(Option::is_some) {
            break;
        }
    }
    let pairs: Vec<(usize, usize)> = selected
        .iter()
        .enumerate()
        .filter_map(|(k, t)| t.map(|t| (active[k], t)))
        .collect();
    Matched {
        tp: pairs.len(),
        fp: active.len() - pairs.len(),
        fn_: labels.len() - pairs.len(),
        pairs,
    }
}

/// One point of the precision-recall curve.
#[derive(Clone, Debug, Serialize)]
pub struct PrPoint {
    pub ct: f32,
    pub tp: usize,
    pub fp: usize,
    pub fn_: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

/// Precision, recall and F1 (eqs. 4.1, 4.2, 4.4) over the thresholds `cts`
/// for images given as (detections, labels).
pub fn pr_curve(images: &[(Vec<DetBox>, Vec<DetBox>)], cts: &[f32], min_iou: f64) -> Vec<PrPoint> {
    use rayon::prelude::*;
    cts.par_iter()
        .map(|&ct| {
            let (mut tp, mut fp, mut fn_) = (0, 0, 0);
            for (d, l) in images {
                let m = match_boxes(d, l, ct, min_iou);
                tp += m.tp;
                fp += m.fp;
                fn_ += m.fn_;
            }
            let precision = if tp + fp > 0 { tp as f64 / (tp + fp) as f64 } else { 1.0 };
            let recall = if tp + fn_ > 0 {
                tp as f64 / (tp + fn_) as f64
            } else {
                1.0
            };
            let f1 = if precision + recall > 0.0 {
                2.0 * precision * recall / (precision + recall)
            } else {
                0.0
            };
            PrPoint {
                ct,
                tp,
                fp,
                fn_,
                precision,
                recall,
                f1,
            }
        })
        .collect()
}

/// The boxes the depth mask takes ([`crate::mask::BoxMask::Boxes`]):
/// those scoring above C_t `confidence`, as inclusive pixel boxes (x0, y0,
/// x1, y1). A box that lies mostly (≥ [`NESTED`] of its area) inside another
/// is one object seen twice, say a spear's top and the whole spear, which
/// non-maximum suppression at an IOU threshold keeps: the two become their
/// union, so that the cluster stage, which keeps boxes apart
/// ([`crate::cpu::mask_warp::tag`]), does not cut that object in two.
pub fn mask_boxes(dets: impl IntoIterator<Item = DetBox>, confidence: f32) -> Vec<glam::Vec4> {
    let mut kept: Vec<DetBox> = Vec::new();
    for d in dets.into_iter().filter(|b| b.score > confidence) {
        let mut d = d;
        // Merge until no kept box nests with `d` (a union can nest with more).
        while let Some(k) = kept.iter().position(|k| k.overlap_of_smaller(&d) >= NESTED) {
            let k = kept.swap_remove(k);
            d = DetBox {
                x0: d.x0.min(k.x0),
                y0: d.y0.min(k.y0),
                x1: d.x1.max(k.x1),
                y1: d.y1.max(k.y1),
                score: d.score.max(k.score),
                ..d
            };
        }
        kept.push(d);
    }
    kept.into_iter()
        .map(|b| glam::Vec4::new(b.x0, b.y0, b.x1 - 1.0, b.y1 - 1.0))
        .collect()
}

/// The share of a box's area inside another above which [`mask_boxes`]
/// takes the two for one object.
pub const NESTED: f64 = 0.6;

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x0: f32, y0: f32, x1: f32, y1: f32, score: f32) -> DetBox {
        DetBox {
            x0,
            y0,
            x1,
            y1,
            score,
            class: 1,
        }
    }

    #[test]
    fn nested_boxes_merge_and_neighbours_stay_apart() {
        let d = [
            b(0.0, 0.0, 10.0, 40.0, 0.99),  // a spear
            b(1.0, 0.0, 9.0, 12.0, 0.97),   // its top again (all inside): merged
            b(8.0, 0.0, 18.0, 40.0, 0.98),  // its neighbour, 20 % overlap: kept
            b(30.0, 0.0, 40.0, 40.0, 0.50), // below C_t: dropped
            b(8.0, 30.0, 17.0, 46.0, 0.96), // 62.5 % inside the neighbour: merged
        ];
        let m = mask_boxes(d, 0.94);
        assert_eq!(
            m,
            [
                glam::Vec4::new(0.0, 0.0, 9.0, 39.0),
                glam::Vec4::new(8.0, 0.0, 17.0, 45.0)
            ]
        );
        // The union of a merge can swallow a third box it now nests with.
        let m = mask_boxes(
            [
                b(0.0, 0.0, 10.0, 10.0, 1.0),
                b(10.0, 0.0, 20.0, 10.0, 1.0),
                b(4.0, 0.0, 16.0, 10.0, 1.0),
            ],
            0.5,
        );
        assert_eq!(m, [glam::Vec4::new(0.0, 0.0, 19.0, 9.0)]);
    }

    #[test]
    fn iou_by_hand() {
        let a = b(0.0, 0.0, 10.0, 10.0, 1.0);
        assert_eq!(a.iou(&a), 1.0);
        // Half overlap: 50 / 150.
        assert!((a.iou(&b(5.0, 0.0, 15.0, 10.0, 1.0)) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.iou(&b(10.0, 0.0, 20.0, 10.0, 1.0)), 0.0);
        assert_eq!(b(3.0, 3.0, 3.0, 9.0, 1.0).iou(&a), 0.0, "empty box");
        assert_eq!(DetBox::from_voc([0, 0, 9, 9], 1.0, 1).area(), 100.0);
    }

    #[test]
    fn two_boxes_on_one_label() {
        // Label L = [0,10]²; box 0 IOU 1/3, box 1 IOU 0.81: box 1 wins, box 0 is FP, no FN.
        let label = b(0.0, 0.0, 10.0, 10.0, 1.0);
        let d = [b(5.0, 0.0, 15.0, 10.0, 0.9), b(0.0, 0.0, 9.0, 9.0, 0.8)];
        let m = match_boxes(&d, &[label], 0.5, 0.3);
        assert_eq!(
            m,
            Matched {
                tp: 1,
                fp: 1,
                fn_: 0,
                pairs: vec![(1, 0)]
            }
        );
    }

    #[test]
    fn one_box_over_two_labels_and_a_second_round() {
        // Box 0 overlaps label A (IOU 0.43) and B (IOU 0.25); box 1 overlaps A only (IOU 0.9).
        // Round 1: both vote A; A takes box 1 and rejects box 0 (its IOU for A → 0).
        // Round 2: box 0 votes B and gets it. TP 2, FP 0, FN 0.
        let a = b(0.0, 0.0, 10.0, 10.0, 1.0);
        let bb = b(10.0, 0.0, 20.0, 10.0, 1.0);
        let d = [b(4.0, 0.0, 14.0, 10.0, 0.9), b(0.0, 0.0, 10.0, 9.0, 0.9)];
        // Box 0: IOU 60/140 with A, 40/160 with B; box 1: 90/100 with A.
        assert!((d[0].iou(&a) - 60.0 / 140.0).abs() < 1e-12 && (d[0].iou(&bb) - 0.25).abs() < 1e-12);
        let m = match_boxes(&d, &[a, bb], 0.5, 0.2);
        assert_eq!(m.pairs, vec![(0, 1), (1, 0)], "{m:?}");
        assert_eq!((m.tp, m.fp, m.fn_), (2, 0, 0));
        // With only box 0, it takes the better label A and B is a FN.
        let m = match_boxes(&d[..1], &[a, bb], 0.5, 0.2);
        assert_eq!((m.tp, m.fp, m.fn_, m.pairs.clone()), (1, 0, 1, vec![(0, 0)]));
    }

    #[test]
    fn thresholds_at_the_boundary() {
        let label = b(0.0, 0.0, 10.0, 10.0, 1.0);
        let d = b(5.0, 0.0, 15.0, 10.0, 0.5); // IOU exactly 1/3
                                              // Score equal to C_t does not pass ("higher than C_t").
        assert_eq!(match_boxes(&[d], &[label], 0.5, 0.1).tp, 0);
        assert_eq!(match_boxes(&[d], &[label], 0.499, 0.1).tp, 1);
        // IOU equal to the minimum overlap counts (only values less are zeroed).
        let third = d.iou(&label);
        assert_eq!(match_boxes(&[d], &[label], 0.0, third).tp, 1);
        let m = match_boxes(&[d], &[label], 0.0, third + 1e-9);
        assert_eq!((m.tp, m.fp, m.fn_), (0, 1, 1));
        // No boxes, no labels.
        assert_eq!(match_boxes(&[], &[label], 0.0, 0.5).fn_, 1);
        assert_eq!(match_boxes(&[d], &[], 0.0, 0.5).fp, 1);
    }
}
