//! Which depth pixels may hold spears (thesis section 3.4.2): a detector's
//! boxes warped into depth space through the homography, or on simulated
//! frames the truth's spear labels, or every pixel. The per-point box tag is
//! `cpu::mask_warp::tag` (the kernels' twin); this module holds the masks and
//! the truth-label helpers.

use std::collections::{HashMap, HashSet};

use glam::{Vec2, Vec4};

use crate::error::{Error, Result};
use crate::frame::OrganisedCloud;
use crate::layout::ResidualParams;

/// The bit of a simulated label that marks a flying pixel (the object's
/// label is in the other 15 bits).
pub const FLYING_BIT: u16 = 0x8000;

/// Which depth pixels may hold spears.
pub enum BoxMask<'a> {
    /// Every pixel.
    None,
    /// Pixels inside the boxes (grown by 4 px) of these labels (simulated truth).
    Labels {
        labels: &'a [u16],
        spears: &'a HashSet<u16>,
    },
    /// A detector's RGB boxes (inclusive pixel boxes x0, y0, x1, y1), warped
    /// into depth space through the homography: `rgb_of` is the RGB pixel of
    /// every depth pixel (`cpu::mask_warp::rgb_table`). The test is the
    /// `mask_warp` kernel's.
    Boxes {
        boxes: &'a [Vec4],
        rgb_of: &'a [Vec2],
        margin: f32,
        /// Where the depth camera was, in its present frame, when the boxes
        /// were made (metres; zero for boxes of this very frame): a point is
        /// tested at the depth pixel it had then (the `residual` kernel).
        shift: [f32; 3],
    },
}

impl BoxMask<'_> {
    /// The mask's per-pixel tables cover a frame of `n` pixels (an error
    /// naming both sizes otherwise).
    pub fn check(&self, n: usize) -> Result<()> {
        match self {
            BoxMask::None => Ok(()),
            BoxMask::Labels { labels, .. } if labels.len() < n => Err(Error::Frame(format!(
                "label image has {} pixels, the frame {n}",
                labels.len()
            ))),
            BoxMask::Boxes { rgb_of, .. } if rgb_of.len() < n => Err(Error::Frame(format!(
                "mask table has {} pixels, the frame {n}",
                rgb_of.len()
            ))),
            _ => Ok(()),
        }
    }
}

/// The cloud with every point outside boxes made at an earlier pose removed,
/// and each kept point's box tag in `w` (as `mask_warp` writes them): the
/// `residual` kernel's reprojection (`camera` holds the shift), on the CPU.
pub fn tag_shifted(
    camera: &ResidualParams,
    cloud: &OrganisedCloud,
    boxes: &[Vec4],
    rgb_of: &[Vec2],
    margin: f32,
) -> OrganisedCloud {
    let points = cloud
        .points
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let t = if p.w != 0.0 {
                crate::cpu::residual::box_tag(camera, p, i, rgb_of, boxes, margin)
            } else {
                0
            };
            if t != 0 {
                p.truncate().extend(t as f32)
            } else {
                Vec4::ZERO
            }
        })
        .collect();
    OrganisedCloud {
        width: cloud.width,
        height: cloud.height,
        points,
    }
}

/// Invalidate every point outside the depth-image boxes (grown by 4 px) of
/// the pixels labelled with one of `spears` (flying pixels included): the
/// simulator's truth standing in for a detector.
pub fn truth_label_mask(labels: &[u16], spears: &HashSet<u16>, cloud: &mut OrganisedCloud) {
    let keep = truth_label_keep(labels, spears, cloud.width as usize, cloud.height as usize);
    for (p, k) in cloud.points.iter_mut().zip(keep) {
        if !k {
            *p = Vec4::ZERO;
        }
    }
}

/// Per pixel of a `w x h` image: inside the box (grown by 4 px) of a pixel
/// labelled with one of `spears` ([`truth_label_mask`]'s test).
pub fn truth_label_keep(labels: &[u16], spears: &HashSet<u16>, w: usize, h: usize) -> Vec<bool> {
    let mut keep = vec![false; w * h];
    for b in truth_boxes(labels, spears, w, h) {
        for v in b[1]..b[3] {
            keep[v * w + b[0]..v * w + b[2]].fill(true);
        }
    }
    keep
}

/// The depth-image box of each of `spears` seen in `labels`, grown by 4 px
/// and clipped, as half-open [u0, v0, u1, v1], in label order.
fn truth_boxes(labels: &[u16], spears: &HashSet<u16>, w: usize, h: usize) -> Vec<[usize; 4]> {
    let mut boxes: HashMap<u16, [usize; 4]> = Default::default();
    for (i, &l) in labels.iter().enumerate().take(w * h) {
        let l = l & !FLYING_BIT;
        if spears.contains(&l) {
            let (u, v) = (i % w, i / w);
            let b = boxes.entry(l).or_insert([u, v, u, v]);
            *b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
    }
    let mut out: Vec<(u16, [usize; 4])> = boxes
        .into_iter()
        .map(|(l, b)| {
            (
                l,
                [
                    b[0].saturating_sub(4),
                    b[1].saturating_sub(4),
                    (b[2] + 5).min(w),
                    (b[3] + 5).min(h),
                ],
            )
        })
        .collect();
    out.sort_unstable_by_key(|&(l, _)| l);
    out.into_iter().map(|(_, b)| b).collect()
}

/// [`truth_label_mask`] with box tags, as a detector's mask gives them: a
/// kept point's `w` becomes its tag by `cpu::mask_warp::tag` (1 + the
/// index of the box holding its pixel whose centre is nearest in x), so
/// that clusters never span two spears' boxes.
pub fn truth_box_tags(labels: &[u16], spears: &HashSet<u16>, cloud: &mut OrganisedCloud) {
    let w = cloud.width as usize;
    // Inclusive pixel corners, as `mask_warp` reads a box.
    let boxes: Vec<Vec4> = truth_boxes(labels, spears, w, cloud.height as usize)
        .iter()
        .map(|b| Vec4::new(b[0] as f32, b[1] as f32, (b[2] - 1) as f32, (b[3] - 1) as f32))
        .collect();
    for (i, p) in cloud.points.iter_mut().enumerate() {
        let q = Vec2::new((i % w) as f32, (i / w) as f32);
        match crate::cpu::mask_warp::tag(&boxes, q, 0.0) {
            t if t > 0 && p.w > 0.0 => p.w = t as f32,
            _ => *p = Vec4::ZERO,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_boxes_grow_by_four_pixels_and_ignore_the_flying_bit() {
        // A 20 x 10 image with one spear pixel (label 3, flagged flying) at (10, 5).
        let (w, h) = (20, 10);
        let mut labels = vec![0u16; w * h];
        labels[5 * w + 10] = 3 | FLYING_BIT;
        labels[0] = 7; // not a spear
        let keep = truth_label_keep(&labels, &HashSet::from([3]), w, h);
        let kept: Vec<(usize, usize)> = (0..w * h).filter(|&i| keep[i]).map(|i| (i % w, i / w)).collect();
        assert_eq!(kept.len(), 9 * 9);
        assert!(kept.iter().all(|&(u, v)| (6..=14).contains(&u) && (1..=9).contains(&v)));
        assert!(BoxMask::Labels {
            labels: &labels,
            spears: &HashSet::new()
        }
        .check(w * h + 1)
        .is_err());
        assert!(BoxMask::None.check(usize::MAX).is_ok());
    }

    #[test]
    fn truth_tags_split_overlapping_boxes_by_the_nearest_centre_in_x() {
        // Spear 3 fills columns 4-5 and spear 5 columns 12-13 of rows 4-5 of a
        // 30 x 10 image; grown by 4 px their boxes overlap over columns 8-9.
        let (w, h) = (30, 10);
        let mut labels = vec![0u16; w * h];
        for v in 4..6 {
            labels[v * w + 4] = 3;
            labels[v * w + 5] = 3;
            labels[v * w + 12] = 5;
            labels[v * w + 13] = 5 | FLYING_BIT;
        }
        let mut cloud = OrganisedCloud {
            width: w as u32,
            height: h as u32,
            points: vec![Vec4::new(0.0, 0.0, 1.0, 1.0); w * h],
        };
        cloud.points[5 * w + 7] = Vec4::ZERO;
        // Spear 7, one pixel at (20, 9): its box spans columns 16-24, rows 5-9.
        labels[9 * w + 20] = 7;
        truth_box_tags(&labels, &HashSet::from([3, 5, 7]), &mut cloud);
        let tag = |u: usize, v: usize| cloud.points[v * w + u].w;
        // Box 1 spans columns 0-9, box 2 columns 8-17 (half-open 0..10, 8..18).
        assert_eq!(
            (tag(0, 4), tag(7, 4), tag(8, 4), tag(9, 4), tag(17, 4)),
            (1.0, 1.0, 1.0, 2.0, 2.0)
        );
        // (16, 9) is 3.5 px from box 2's centre in x and 4 from box 3's; by
        // the Euclidean distance box 3's centre (20, 7) would be the nearer.
        assert_eq!((tag(16, 9), tag(18, 9), tag(16, 4)), (2.0, 3.0, 2.0));
        // Outside every box, and an invalid point, stay invalid.
        assert_eq!((tag(18, 4), tag(5, 0).max(tag(5, 9)), tag(7, 5)), (0.0, 1.0, 0.0));
        assert_eq!(tag(25, 9), 0.0);
        assert_eq!(cloud.points[4 * w + 18], Vec4::ZERO);
    }
}
