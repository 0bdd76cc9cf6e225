//! Spear stages on the CPU in f64, the references of the GPU kernels
//! `cp_filter` and `spear_model` (whose f32 twins are in `src/cpu/`): the
//! band-wise closest-point filter (thesis section 3.5.3, eq. 3.35, in
//! [`cp_filter`]), spear models from clusters (section 3.6.1, in [`model`])
//! and the test of whether a spear's top is seen ([`top_view`]).
//!
//! Both stages cut a cluster into bands by planes parallel to the soil
//! plane, evenly spaced along its normal between the cluster's lowest and
//! highest points (heights h = a x + b y + c z + d with the unit normal
//! towards the camera, so h > 0 above the soil). `docs/stages.md` says how
//! the thesis' wording was read and what each departure from it measured.

use glam::{DVec3, Vec4};
use serde::Serialize;

pub mod cp_filter;
pub mod model;
pub mod stack;
pub mod top_view;

pub use cp_filter::{cp_filter, cp_filter_with, CpFilterConfig};
pub use model::{median_width, spear_model, spear_model_with, SpearModelConfig};
pub use stack::stack_fragments;
pub use top_view::{TopView, TopViewConfig};

/// One modelled spear, in the depth camera's frame (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SpearObservation {
    /// Where the model's axis meets the soil plane.
    pub base: [f64; 3],
    pub top: [f64; 3],
    /// Length from base to top in a straight line (the thesis' polyline
    /// through the band centroids reads long with their range noise).
    pub length: f64,
    /// Height of the top above the soil plane.
    pub z_height: f64,
    /// Band widths across the view direction, bottom to top.
    pub widths: Widths,
    pub n_points: usize,
    pub cluster_id: usize,
    /// Height of the lowest modelled point above the soil plane: above
    /// `max_base_height`, a fragment ([`stack`] joins it to the spear it
    /// continues or drops it).
    pub bottom: f64,
}

/// Height of `p` above `plane` in f64 (the reference's test of "above the soil").
pub fn height_above(plane: &[f64; 4], p: Vec4) -> f64 {
    height(plane, v3(p))
}

fn height(plane: &[f64; 4], p: DVec3) -> f64 {
    plane[0] * p.x + plane[1] * p.y + plane[2] * p.z + plane[3]
}

fn v3(p: Vec4) -> DVec3 {
    DVec3::new(p.x as f64, p.y as f64, p.z as f64)
}

/// Bands a model can have (the GPU kernel's limit as well).
pub const MAX_BANDS: usize = crate::cpu::spear_model::MAX_BANDS;

/// Band widths of one model, bottom to top (non-empty bands only), stored
/// inline so a model is built without allocating.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Widths {
    n: usize,
    w: [f64; MAX_BANDS],
}

impl Widths {
    /// The first [`MAX_BANDS`] of `w`.
    pub fn from_slice(w: &[f64]) -> Self {
        let mut out = Widths::default();
        for &v in w {
            out.push(v);
        }
        out
    }

    fn push(&mut self, v: f64) {
        if self.n < MAX_BANDS {
            self.w[self.n] = v;
            self.n += 1;
        }
    }
}

impl std::ops::Deref for Widths {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.w[..self.n]
    }
}

impl Serialize for Widths {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut q = s.serialize_seq(Some(self.n))?;
        for v in self.iter() {
            q.serialize_element(v)?;
        }
        q.end()
    }
}

/// Reusable buffers of [`cp_filter_with`] and [`spear_model_with`]: after the
/// largest cluster has been seen once, neither allocates.
#[derive(Default)]
pub struct SpearScratch {
    band: Vec<u8>,
}

impl SpearScratch {
    /// Room for clusters of up to `points` points without reallocating.
    pub fn with_capacity(points: usize) -> Self {
        SpearScratch {
            band: Vec::with_capacity(points),
        }
    }

    /// Band of each point of `idx` into `self.band`: 0..bands, with the
    /// cluster's lowest and highest heights, or `None` for a flat cluster.
    fn bands_of(&mut self, plane: &[f64; 4], points: &[Vec4], idx: &[u32], bands: usize) -> Option<(f64, f64)> {
        let (lo, hi) = idx.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &i| {
            let x = height(plane, v3(points[i as usize]));
            (a.min(x), b.max(x))
        });
        self.band.clear();
        if !(hi > lo) || bands == 0 {
            return None;
        }
        let step = (hi - lo) / bands as f64;
        self.band.extend(
            idx.iter()
                .map(|&i| (((height(plane, v3(points[i as usize])) - lo) / step) as usize).min(bands - 1) as u8),
        );
        Some((lo, hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Front half of a vertical cylinder of radius 10 mm (axis at x = 0, z = 0.9 in the camera frame; the
    /// soil plane y = 0.3 with the camera above it: plane (0, -1, 0, 0.3)),
    /// plus flying pixels smeared behind it along the optical axis.
    pub(super) fn spear(flying: bool) -> (Vec<Vec4>, [f64; 4]) {
        let r = 0.01f32;
        let mut pts = Vec::new();
        for k in 0..40 {
            let y = 0.3 - 0.005 * k as f32; // up from the soil (y down in the camera frame)
                                            // Pixels sample the silhouette evenly across it (uniform in x).
            for a in 0..9 {
                let x = r * (-1.0 + a as f32 / 4.0);
                pts.push(Vec4::new(x, y, 0.9 - (r * r - x * x).max(0.0).sqrt(), 1.0));
            }
            if flying {
                pts.push(Vec4::new(r, y, 0.95 + 0.001 * k as f32, 1.0));
            }
        }
        (pts, [0.0, -1.0, 0.0, 0.3])
    }
}
