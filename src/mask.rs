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
    let mut boxes: HashMap<u16, [usize; 4]> = Default::default();
    for (i, &l) in labels.iter().enumerate().take(w * h) {
        let l = l & !FLYING_BIT;
        if spears.contains(&l) {
            let (u, v) = (i % w, i / w);
            let b = boxes.entry(l).or_insert([u, v, u, v]);
            *b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        }
    }
    let mut keep = vec![false; w * h];
    for b in boxes.values() {
        for v in b[1].saturating_sub(4)..(b[3] + 5).min(h) {
            keep[v * w + b[0].saturating_sub(4)..v * w + (b[2] + 5).min(w)].fill(true);
        }
    }
    keep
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
}
