//! Is a spear's top seen, or may the spear go on where the camera cannot
//! see? The test runs on the raw depth image, so both backends share it.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::calib::CameraCalibration;
use crate::check;
use crate::error::Result;
use crate::frame::DepthFrame;

/// The `[top_view]` section. Looking along the row, a spear is often
/// crossed by a nearer one or a leaf, and its length is then a lower bound.
/// With `rows` > 0, the register averages only the lengths of detections
/// whose top is seen: the top is projected into the depth image, and it may
/// be hidden when any of the `rows` pixels above it (its column and the two
/// beside it) is nearer than the top by more than `closer`, or off the image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TopViewConfig {
    /// Rows above the top to look at (default 0: never hidden, every length
    /// counts, as in the thesis; 3 is a working value).
    pub rows: u32,
    /// A return this much nearer than the top hides it, metres (default 0.03).
    pub closer: f64,
}

impl Default for TopViewConfig {
    fn default() -> Self {
        TopViewConfig { rows: 0, closer: 0.03 }
    }
}

/// [`TopViewConfig`]'s test for one camera.
#[derive(Clone, Debug)]
pub struct TopView {
    pub cfg: TopViewConfig,
    calib: CameraCalibration,
}

impl TopViewConfig {
    /// Every field in range (section `[top_view]`).
    pub fn validate(&self) -> Result<()> {
        check::range("top_view", "rows", self.rows, 0, 64)?;
        check::non_negative("top_view", "closer", self.closer)
    }
}

impl TopView {
    pub fn new(calib: &CameraCalibration, cfg: TopViewConfig) -> Self {
        TopView {
            cfg,
            calib: calib.clone(),
        }
    }

    /// May the top point `top` (camera frame, metres) be hidden in `depth`?
    /// A frame of another size than the calibration's: always.
    pub fn hidden(&self, depth: &DepthFrame, top: [f64; 3]) -> bool {
        let c = &self.calib;
        if self.cfg.rows == 0 {
            return false;
        }
        if !(top[2] > 0.0) || (depth.width, depth.height) != (c.width, c.height) {
            return true;
        }
        let (u, v) = c.pixel_of(top);
        let (u, v) = (u.round(), v.round());
        let rows = self.cfg.rows as f64;
        if !(u >= 1.0 && u <= c.width as f64 - 2.0 && v >= rows && v < c.height as f64) {
            return true;
        }
        let (u, v, w) = (u as usize, v as usize, c.width as usize);
        let near = top[2] - self.cfg.closer;
        (v - self.cfg.rows as usize..v).any(|r| {
            // A frame whose data is short (its fields are public) hides the top.
            (u - 1..=u + 1).any(|q| {
                depth
                    .data
                    .get(r * w + q)
                    .is_none_or(|&d| d != 0 && (d as f64 * c.depth_scale) < near)
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A top seen against the soil behind counts; a nearer return just above
    /// it, or the image's edge, hides it; `rows` 0 turns the test off.
    #[test]
    fn a_top_is_hidden_by_something_nearer_just_above_it() {
        let mut calib = crate::sim::kinect_v2();
        calib.distortion = Default::default();
        let (w, h) = (calib.width as usize, calib.height as usize);
        // Everything 2.0 m away (z), a spear top at pixel (300, 200), 1.5 m.
        let mut depth = vec![2000u16; w * h];
        let top = [
            (300.0 - calib.cx) * 1.5 / calib.fx,
            (200.0 - calib.cy) * 1.5 / calib.fy,
            1.5,
        ];
        depth[200 * w + 300] = 1500;
        let frame = |d: &Vec<u16>| crate::frame::DepthFrame::new(w as u32, h as u32, d.clone()).unwrap();
        let view = TopView::new(&calib, TopViewConfig { rows: 3, closer: 0.03 });
        assert!(!view.hidden(&frame(&depth), top), "seen against the soil");
        // A leaf 40 mm nearer, three rows up and one column over: hidden.
        let mut leaf = depth.clone();
        leaf[197 * w + 301] = 1460;
        assert!(view.hidden(&frame(&leaf), top));
        // 20 mm nearer is within `closer` (noise, the tip itself): seen.
        let mut tip = depth.clone();
        tip[199 * w + 300] = 1480;
        assert!(!view.hidden(&frame(&tip), top));
        // Four rows up is beyond `rows`: seen; an invalid pixel (0) hides nothing.
        let mut far = depth.clone();
        far[196 * w + 300] = 1000;
        far[199 * w + 299] = 0;
        assert!(!view.hidden(&frame(&far), top));
        // At the top edge of the image, or behind the camera: hidden.
        let edge = [top[0], (1.0 - calib.cy) * 1.5 / calib.fy, 1.5];
        assert!(view.hidden(&frame(&depth), edge));
        assert!(view.hidden(&frame(&depth), [0.0, 0.0, -1.0]));
        // A frame of another size: hidden (no pixel to trust).
        let small = crate::frame::DepthFrame::new(4, 4, vec![0; 16]).unwrap();
        assert!(view.hidden(&small, top));
        // Off.
        let off = TopView::new(&calib, TopViewConfig::default());
        assert!(!off.hidden(&frame(&leaf), top));
    }
}
