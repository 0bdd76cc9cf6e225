//! Camera calibration: pinhole intrinsics with Brown-Conrady distortion, read
//! from `calibration/*.toml`, and the per-pixel ray table that
//! `depth_to_points` multiplies by depth.
//!
//! Thesis eq. 3.1 (line ~2360 of `reference/thesis.txt`) back-projects pixel
//! (u, v) with depth z as x = (u - cx) z / fx, y = (v - cy) z / fy. We keep that
//! form but precompute, once per calibration, the undistorted normalised ray
//! r(u, v) = (x/z, y/z, 1), so the kernel is one multiply per coordinate and
//! the GPU and CPU twins give bit-identical points. Pixel centres are at
//! integer (u, v), as in OpenCV and PCL.

use std::path::Path;

use glam::Vec4;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Brown-Conrady distortion coefficients: OpenCV's (and ROS') "plumb bob"
/// (k1, k2, k3, p1, p2), and its "rational polynomial" when any of k4, k5,
/// k6 is set (the radial factor divided by 1 + k4 r² + k5 r⁴ + k6 r⁶).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub p1: f64,
    pub p2: f64,
    pub k4: f64,
    pub k5: f64,
    pub k6: f64,
}

impl Distortion {
    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        *self == Distortion::default()
    }

    /// Distort an undistorted normalised coordinate (x, y) into (xd, yd).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = self.radial(r2).0;
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// The radial factor at r² and its derivative by r².
    fn radial(&self, r2: f64) -> (f64, f64) {
        let a = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let da = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let b = 1.0 + r2 * (self.k4 + r2 * (self.k5 + r2 * self.k6));
        let db = self.k4 + r2 * (2.0 * self.k5 + 3.0 * r2 * self.k6);
        (a / b, (da * b - a * db) / (b * b))
    }

    /// Invert [`Distortion::distort`] by Newton's method. `None` when it does
    /// not converge (outside the model's valid domain).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_zero() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                return Some((x, y));
            }
            // Jacobian of distort at (x, y).
            let r2 = x * x + y * y;
            let (radial, dradial) = self.radial(r2); // and d radial / d r2
            let j00 = radial + x * dradial * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
            let j01 = x * dradial * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
            let j10 = y * dradial * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
            let j11 = radial + y * dradial * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
            let det = j00 * j11 - j01 * j10;
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
            if !x.is_finite() || !y.is_finite() {
                return None;
            }
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-10 && (fy - yd).abs() < 1e-10).then_some((x, y))
    }
}

/// Pinhole intrinsics of one camera, pixels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    /// Free text: which camera, and whether the values are nominal or measured.
    #[serde(default)]
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Metres per raw depth unit (0.001 for millimetre depth).
    #[serde(default = "default_depth_scale")]
    pub depth_scale: f64,
    #[serde(default)]
    pub distortion: Distortion,
}

fn default_depth_scale() -> f64 {
    0.001
}

/// The calibration file: one `[depth]` camera (an `[rgb]` camera and the
/// homography come with the detector stage).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    pub depth: CameraCalibration,
}

impl CameraCalibration {
    /// Read the `[depth]` camera of a calibration TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text).map_err(|what| Error::format(path, what))
    }

    /// [`CameraCalibration::load`] from text; the error says what is wrong.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let file: CalibrationFile = toml::from_str(text).map_err(|e| format!("calibration TOML: {e}"))?;
        file.depth.validate().map_err(|what| format!("[depth]: {what}"))?;
        Ok(file.depth)
    }

    /// Check that the values can describe a camera.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!("image size {}x{} must be positive", self.width, self.height));
        }
        // A focal length outside [1, 1e6] pixels or a depth unit outside
        // (0, 10] metres is a typo, not a camera (fx = 1e-300 made every ray infinite).
        for (name, v, lo, hi) in [("fx", self.fx, 1.0, 1e6), ("fy", self.fy, 1.0, 1e6)] {
            if !(v >= lo && v <= hi) {
                return Err(format!(
                    "{name} = {} must be in [{lo}, {hi}] pixels",
                    crate::check::shown(v)
                ));
            }
        }
        if !(self.depth_scale > 0.0 && self.depth_scale <= 10.0) {
            return Err(format!(
                "depth_scale = {} must be in (0, 10] metres per depth unit",
                crate::check::shown(self.depth_scale)
            ));
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(format!("{name} = {v} must be finite"));
            }
        }
        let d = &self.distortion;
        if ![d.k1, d.k2, d.k3, d.p1, d.p2, d.k4, d.k5, d.k6]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err("distortion coefficients must be finite".into());
        }
        Ok(())
    }

    /// Pixel (u, v) of a camera-frame point in front of the camera
    /// (`z` > 0; the caller checks): Brown-Conrady, then the intrinsics.
    pub fn pixel_of(&self, p: [f64; 3]) -> (f64, f64) {
        let (xd, yd) = self.distortion.distort(p[0] / p[2], p[1] / p[2]);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// The per-pixel ray table: `(x/z, y/z, 1, valid)` for every pixel,
    /// row-major. Pixels whose distortion cannot be inverted get `valid = 0`.
    pub fn ray_table(&self) -> RayTable {
        use rayon::prelude::*;
        let (w, h) = (self.width as usize, self.height as usize);
        let mut rays = vec![Vec4::ZERO; w * h];
        rays.par_chunks_mut(w.max(1)).enumerate().for_each(|(v, row)| {
            for (u, ray) in row.iter_mut().enumerate() {
                let xd = (u as f64 - self.cx) / self.fx;
                let yd = (v as f64 - self.cy) / self.fy;
                *ray = match self.distortion.undistort(xd, yd) {
                    Some((x, y)) => Vec4::new(x as f32, y as f32, 1.0, 1.0),
                    None => Vec4::ZERO,
                };
            }
        });
        RayTable {
            width: self.width,
            height: self.height,
            depth_scale: self.depth_scale as f32,
            rays,
        }
    }
}

/// Undistorted normalised rays of every pixel of one camera (see [`CameraCalibration::ray_table`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RayTable {
    pub width: u32,
    pub height: u32,
    /// Metres per raw depth unit.
    pub depth_scale: f32,
    pub rays: Vec<Vec4>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinect_like() -> Distortion {
        Distortion {
            k1: 0.0905474,
            k2: -0.26819,
            k3: 0.0950862,
            p1: 0.001,
            p2: -0.0005,
            ..Default::default()
        }
    }

    /// OpenCV's rational model as ROS' `rational_polynomial` gives it
    /// (coefficients of the order a wide-angle lens has).
    fn rational() -> Distortion {
        Distortion {
            k1: 0.8,
            k2: -0.1,
            k3: 0.01,
            k4: 1.1,
            k5: 0.2,
            k6: -0.01,
            ..kinect_like()
        }
    }

    #[test]
    fn the_rational_model_divides_the_radial_factor() {
        let d = rational();
        let (x, y) = (0.3, -0.2);
        let r2: f64 = x * x + y * y;
        let want =
            (1.0 + 0.8 * r2 - 0.1 * r2 * r2 + 0.01 * r2.powi(3)) / (1.0 + 1.1 * r2 + 0.2 * r2 * r2 - 0.01 * r2.powi(3));
        let plain = Distortion { p1: 0.0, p2: 0.0, ..d };
        let (xd, yd) = plain.distort(x, y);
        assert!((xd - x * want).abs() < 1e-15 && (yd - y * want).abs() < 1e-15);
        assert_undistort_inverts(&d);
    }

    /// Over a grid of normalised points out to the image's corners.
    fn assert_undistort_inverts(d: &Distortion) {
        for i in 0..=20 {
            for j in 0..=20 {
                let (x, y) = (-0.7 + 0.07 * i as f64, -0.6 + 0.06 * j as f64);
                let (xd, yd) = d.distort(x, y);
                let (ux, uy) = d.undistort(xd, yd).expect("converges");
                assert!(
                    (ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9,
                    "({x},{y}) -> ({ux},{uy})"
                );
            }
        }
    }

    #[test]
    fn undistort_inverts_distort() {
        assert_undistort_inverts(&kinect_like());
    }

    #[test]
    fn pinhole_rays_follow_eq_3_1() {
        let c = CameraCalibration {
            name: String::new(),
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 320.0,
            cy: 240.0,
            depth_scale: 0.001,
            distortion: Distortion::default(),
        };
        let t = c.ray_table();
        let r = t.rays[100 * 640 + 20];
        assert_eq!(
            r,
            Vec4::new(
                ((20.0 - 320.0) / 525.0) as f32,
                ((100.0 - 240.0) / 525.0) as f32,
                1.0,
                1.0
            )
        );
    }

    #[test]
    fn bad_calibration_values_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(
            &p,
            "[depth]\nwidth = 10\nheight = 10\nfx = -1.0\nfy = 1.0\ncx = 5.0\ncy = 5.0\n",
        )
        .unwrap();
        let e = CameraCalibration::load(&p).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("fx"), "{e}");
        std::fs::write(&p, "[depth]\nwidth = 10\n").unwrap();
        let e = CameraCalibration::load(&p).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("missing field"), "{e}");
    }
}
