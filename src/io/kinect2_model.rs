//! The Kinect v2's depth → colour mapping in our code: the model the device's
//! factory parameters describe, as libfreenect2's `Registration` evaluates it
//! (`src/registration.cpp`: `depth_to_color`, then `apply`). An undistorted
//! depth pixel (x, y) at depth z maps to the colour pixel
//!
//!   m = ((x − c_x^ir) q_d, (y − c_y^ir) q_d),  q_d = 0.01
//!   w_x, w_y = the two cubic polynomials in m (coefficients `mx`, `my`)
//!   r_x = w_x / (f_x q_c) − s_m / s_d,          q_c = 0.002199
//!   u = (r_x + s_m / z) f_x + c_x,   v = w_y / q_c + c_y
//!
//! with s_m / z the parallax of the colour camera's offset (z in mm). Always
//! built (pure arithmetic); the `kinect2` tests hold it against libfreenect2.

/// The colour camera's factory parameters (libfreenect2's
/// `ColorCameraParams`); the polynomial coefficients in its order: x³, y³,
/// x²y, xy², x², y², xy, x, y, 1.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourModel {
    /// The IR camera's principal point, pixels.
    pub ir_cx: f64,
    pub ir_cy: f64,
    pub fx: f64,
    pub cx: f64,
    pub cy: f64,
    pub shift_d: f64,
    pub shift_m: f64,
    pub mx: [f64; 10],
    pub my: [f64; 10],
}

const DEPTH_Q: f64 = 0.01;
const COLOR_Q: f64 = 0.002199;

fn cubic(c: &[f64; 10], x: f64, y: f64) -> f64 {
    c[0] * x * x * x
        + c[1] * y * y * y
        + c[2] * x * x * y
        + c[3] * y * y * x
        + c[4] * x * x
        + c[5] * y * y
        + c[6] * x * y
        + c[7] * x
        + c[8] * y
        + c[9]
}

impl ColourModel {
    /// The colour pixel of undistorted depth pixel (x, y) at `z_mm`
    /// millimetres; `None` without a depth.
    pub fn colour_pixel(&self, x: f64, y: f64, z_mm: f64) -> Option<(f64, f64)> {
        if !(z_mm > 0.0 && z_mm.is_finite()) || self.shift_d == 0.0 || self.fx == 0.0 {
            return None;
        }
        let (mx, my) = ((x - self.ir_cx) * DEPTH_Q, (y - self.ir_cy) * DEPTH_Q);
        let rx = cubic(&self.mx, mx, my) / (self.fx * COLOR_Q) - self.shift_m / self.shift_d;
        let v = cubic(&self.my, mx, my) / COLOR_Q + self.cy;
        Some(((rx + self.shift_m / z_mm) * self.fx + self.cx, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only the linear terms: u and v are then affine in (x, y) plus the parallax.
    fn linear() -> ColourModel {
        let mut mx = [0.0; 10];
        let mut my = [0.0; 10];
        mx[7] = 0.6;
        my[8] = 0.6;
        ColourModel {
            ir_cx: 256.0,
            ir_cy: 212.0,
            fx: 1000.0,
            cx: 960.0,
            cy: 540.0,
            shift_d: 800.0,
            shift_m: 50.0,
            mx,
            my,
        }
    }

    #[test]
    fn the_principal_point_maps_to_the_colour_centre_less_the_offset_plus_its_parallax() {
        let m = linear();
        // At z = shift_d the two shift terms cancel.
        let (u, v) = m.colour_pixel(256.0, 212.0, 800.0).unwrap();
        assert!((u - 960.0).abs() < 1e-9 && (v - 540.0).abs() < 1e-9, "{u} {v}");
        // Nearer, the colour pixel moves right by f_x s_m (1/z − 1/s_d).
        let (u2, _) = m.colour_pixel(256.0, 212.0, 400.0).unwrap();
        assert!(
            (u2 - (960.0 + 1000.0 * 50.0 * (1.0 / 400.0 - 1.0 / 800.0))).abs() < 1e-9,
            "{u2}"
        );
        // One depth pixel right: 0.01 · 0.6 / (1000 · 0.002199) · 1000 colour pixels.
        let (u3, v3) = m.colour_pixel(257.0, 213.0, 800.0).unwrap();
        assert!((u3 - 960.0 - 0.006 / 2.199 * 1000.0).abs() < 1e-9, "{u3}");
        assert!((v3 - 540.0 - 0.006 / COLOR_Q).abs() < 1e-9, "{v3}");
        assert!(m.colour_pixel(256.0, 212.0, 0.0).is_none());
    }
}
