//! What the engine is told about the rig differs from the simulated rig:
//! a per-run calibration error (camera tilt and height, the homography H_p,
//! the hand-eye offset, the encoder constant λ of eq. 4.10) and wheel slip
//! that varies along the row, all seeded. The thesis calibrates each of
//! these by hand (sections 4.5.1-4.5.3) and gives no accuracy for any, so
//! every σ here is an assumption; `docs/experiments.md` ("Calibration and
//! odometry error") gives the reasoning for each.

use serde::Serialize;

use crate::rng;
use crate::sim::tof::gaussian;

/// The spread of each error (σ of a zero-mean normal, per run), and slip.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MiscalibrationConfig {
    /// Camera tilt, degrees.
    pub tilt_deg: f64,
    /// Camera height above the soil, metres.
    pub height: f64,
    /// H_p's error as a shift of the RGB image, pixels, per axis.
    pub homography_px: f64,
    /// Hand-eye offset (camera mount → Base Link), metres, per axis (x, y).
    pub hand_eye: f64,
    /// λ's relative error.
    pub encoder_scale: f64,
    /// Wheel slip: the encoder's travel over the true travel is
    /// 1 + s, s a stationary Gauss-Markov process of this mean and σ ...
    pub slip_mean: f64,
    pub slip_sigma: f64,
    /// ... and this correlation time, seconds.
    pub slip_time: f64,
}

impl MiscalibrationConfig {
    /// Every error zero: the engine is told the simulated rig exactly.
    pub fn none() -> Self {
        MiscalibrationConfig {
            tilt_deg: 0.0,
            height: 0.0,
            homography_px: 0.0,
            hand_eye: 0.0,
            encoder_scale: 0.0,
            slip_mean: 0.0,
            slip_sigma: 0.0,
            slip_time: 1.0,
        }
    }

    /// A rig calibrated by hand as the thesis' was (assumptions, see the module doc).
    pub fn field() -> Self {
        MiscalibrationConfig {
            tilt_deg: 0.3,
            height: 0.005,
            homography_px: 2.0,
            hand_eye: 0.003,
            encoder_scale: 0.003,
            slip_mean: 0.005,
            slip_sigma: 0.005,
            slip_time: 2.0,
        }
    }

    /// Every spread and the mean slip times `k` (0: none).
    pub fn scaled(&self, k: f64) -> Self {
        MiscalibrationConfig {
            tilt_deg: self.tilt_deg * k,
            height: self.height * k,
            homography_px: self.homography_px * k,
            hand_eye: self.hand_eye * k,
            encoder_scale: self.encoder_scale * k,
            slip_mean: self.slip_mean * k,
            slip_sigma: self.slip_sigma * k,
            slip_time: self.slip_time,
        }
    }
}

/// One run's errors: what the engine is told minus the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Miscalibration {
    pub tilt_deg: f64,
    pub height: f64,
    /// The RGB pixel the engine's H_p takes for a depth pixel, minus the true one.
    pub homography_px: [f64; 2],
    /// The Base Link's offset along (x) and across (y) the row the engine
    /// assumes, minus the true one, metres.
    pub hand_eye: [f64; 2],
    /// The engine's λ over the true λ, minus 1.
    pub encoder_scale: f64,
}

impl Miscalibration {
    /// The run's draw.
    pub fn draw(cfg: &MiscalibrationConfig, seed: u64) -> Self {
        let g = |k: u64| gaussian(rng::hash64(seed, 0xCA11_B8A7_E000), k);
        Miscalibration {
            tilt_deg: cfg.tilt_deg * g(0),
            height: cfg.height * g(1),
            homography_px: [cfg.homography_px * g(2), cfg.homography_px * g(3)],
            hand_eye: [cfg.hand_eye * g(4), cfg.hand_eye * g(5)],
            encoder_scale: cfg.encoder_scale * g(6),
        }
    }

    /// H_p (RGB → depth) as the engine holds it: the true one after the RGB
    /// image is moved by `homography_px`, so that the engine's inverse maps
    /// a depth pixel to the true RGB pixel plus the shift.
    pub fn homography(&self, h: &crate::homography::H) -> crate::homography::H {
        // H times the translation by (−dx, −dy): only the last column changes.
        let [dx, dy] = self.homography_px;
        h.map(|r| [r[0], r[1], r[2] - r[0] * dx - r[1] * dy])
    }
}

/// The wheel encoder's distance along a run: the true travel times
/// (1 + slip) times (1 + λ's error), integrated step by step.
#[derive(Clone, Debug)]
pub struct WheelEncoder {
    cfg: MiscalibrationConfig,
    scale: f64,
    seed: u64,
    step: u64,
    slip: f64,
    last_x: Option<f64>,
    /// The encoder's distance so far, metres (as the engine's λ reads it).
    pub distance: f64,
}

impl WheelEncoder {
    pub fn new(cfg: &MiscalibrationConfig, m: &Miscalibration, seed: u64) -> Self {
        let seed = rng::hash64(seed, 0x0D0_5119);
        WheelEncoder {
            cfg: cfg.clone(),
            scale: 1.0 + m.encoder_scale,
            seed,
            step: 0,
            // Start in the stationary distribution.
            slip: cfg.slip_mean + cfg.slip_sigma * gaussian(seed, 0),
            last_x: None,
            distance: 0.0,
        }
    }

    /// The encoder's distance when the true position is `x`, `dt` seconds
    /// after the last call (the first call sets the origin and returns 0).
    pub fn advance(&mut self, x: f64, dt: f64) -> f64 {
        if let Some(last) = self.last_x {
            self.step += 1;
            let c = &self.cfg;
            let a = if c.slip_time > 0.0 {
                (-dt / c.slip_time).exp()
            } else {
                0.0
            };
            let g = gaussian(self.seed, self.step);
            self.slip = c.slip_mean + a * (self.slip - c.slip_mean) + (1.0 - a * a).sqrt() * c.slip_sigma * g;
            self.distance += (x - last) * (1.0 + self.slip) * self.scale;
        }
        self.last_x = Some(x);
        self.distance
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn none_is_exact_and_field_draws_differ_by_seed() {
        let m = Miscalibration::draw(&MiscalibrationConfig::none(), 7);
        assert_eq!(m, Miscalibration::default());
        let mut o = WheelEncoder::new(&MiscalibrationConfig::none(), &m, 7);
        o.advance(1.0, 0.0);
        assert_eq!(o.advance(3.5, 0.1), 2.5);
        let f = MiscalibrationConfig::field();
        let (a, b) = (Miscalibration::draw(&f, 1), Miscalibration::draw(&f, 2));
        assert_ne!(a, b);
        assert_eq!(a, Miscalibration::draw(&f, 1));
        assert_eq!(Miscalibration::draw(&f.scaled(0.0), 1), Miscalibration::default());
    }

    #[test]
    fn the_draws_have_the_configured_spread() {
        let f = MiscalibrationConfig::field();
        let n = 4000;
        let tilts: Vec<f64> = (0..n).map(|s| Miscalibration::draw(&f, s).tilt_deg).collect();
        let sd = (tilts.iter().map(|t| t * t).sum::<f64>() / n as f64).sqrt();
        assert!((sd / f.tilt_deg - 1.0).abs() < 0.05, "{sd}");
        let hx: Vec<f64> = (0..n).map(|s| Miscalibration::draw(&f, s).hand_eye[1]).collect();
        let sd = (hx.iter().map(|t| t * t).sum::<f64>() / n as f64).sqrt();
        assert!((sd / f.hand_eye - 1.0).abs() < 0.05, "{sd}");
    }

    #[test]
    fn slip_has_its_mean_and_spread_and_the_scale_multiplies() {
        let cfg = MiscalibrationConfig {
            encoder_scale: 0.0,
            ..MiscalibrationConfig::field()
        };
        let m = Miscalibration {
            encoder_scale: 0.01,
            ..Default::default()
        };
        // 1 m/s for 2000 s at 30 frames/s: the mean over-read is the mean slip.
        let mut o = WheelEncoder::new(&cfg, &m, 3);
        let dt = 1.0 / 30.0;
        let mut per_step = Vec::new();
        let mut last = o.advance(0.0, dt);
        for k in 1..60_000 {
            let d = o.advance(k as f64 * dt, dt);
            per_step.push((d - last) / dt / 1.01 - 1.0);
            last = d;
        }
        let mean = per_step.iter().sum::<f64>() / per_step.len() as f64;
        let sd = (per_step.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / per_step.len() as f64).sqrt();
        assert!((mean - cfg.slip_mean).abs() < 0.0005, "{mean}");
        assert!((sd / cfg.slip_sigma - 1.0).abs() < 0.1, "{sd}");
        // Neighbouring steps are correlated (correlation time 2 s ≫ one frame).
        let r =
            per_step.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / per_step.len() as f64 / (sd * sd);
        assert!(r > 0.95, "{r}");
    }

    #[test]
    fn the_homography_shift_moves_the_rgb_pixel_a_depth_pixel_maps_to() {
        let h = [[0.9, 0.05, 12.0], [-0.02, 1.1, -5.0], [1e-5, 2e-5, 1.0]];
        let m = Miscalibration {
            homography_px: [3.0, -2.0],
            ..Default::default()
        };
        let (inv, inv_e) = (
            crate::homography::invert(&h).unwrap(),
            crate::homography::invert(&m.homography(&h)).unwrap(),
        );
        let map = |g: &crate::homography::H, u: f64, v: f64| {
            let (x, y) = crate::homography::apply(g, (u, v)).unwrap(); // ok: a test
            [x, y]
        };
        let (a, b) = (map(&inv, 200.0, 150.0), map(&inv_e, 200.0, 150.0));
        assert!(
            (b[0] - a[0] - 3.0).abs() < 1e-9 && (b[1] - a[1] + 2.0).abs() < 1e-9,
            "{a:?} {b:?}"
        );
    }
}
