//! Wheel slip and the encoder constant's error (λ, eq. 4.10) measured from
//! the spears themselves. A spear does not move; if the encoder reads the
//! travel (1 + s) times too long, the points the register gathers of one
//! spear drift forward by s per metre the robot goes (each point is the
//! camera's odometry x plus a true offset). Each point is stamped with the
//! odometry x the engine used and the encoder's own, so that the drift is
//! measured on the encoder's reading whatever correction was applied: the
//! slope of the points' x (moved back onto the encoder's reading) against
//! the encoder's x, within each entry and pooled over the register's
//! entries, is s / (1 + s). The estimate ŝ follows it by `gain` a frame; the engine
//! divides each frame's odometry step by 1 + ŝ. The thesis trusted λ as
//! calibrated (section 4.5.2).

use crate::track::register::Entry;

/// How the estimate follows the register.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipTracking {
    /// Weight of a frame's measured slope, 0 (off: the thesis) to 1.
    pub gain: f64,
    /// |ŝ| is held within this.
    pub max: f64,
    /// A frame's slope counts only when its entries' odometry spreads
    /// (Σ (x − x̄)² within entries) reach this, m².
    pub min_spread: f64,
    /// Only points seen this far ahead of the camera along the row count, m.
    pub ahead: (f64, f64),
}

/// The correction: odometry steps are divided by 1 + `slip`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SlipEstimate {
    pub slip: f64,
    /// Frames whose slope was taken.
    pub updates: u64,
}

/// The pooled within-entry slope of base x (on the encoder's reading:
/// x − corrected + raw) on the encoder's x, with the odometry spread it
/// rests on (m²), over the points seen while the entry's base was between
/// `ahead.0` and `ahead.1` metres ahead of the camera along the row (far
/// points' bases are estimated with a bias that changes with distance:
/// `docs/experiments.md`; the entry's base, not the point's own x, so that
/// the band does not select points by their noise);
/// entries with fewer than `min_points` such points are left out. `None`
/// when nothing spreads.
pub fn pooled_slope<'a>(
    entries: impl IntoIterator<Item = &'a Entry>,
    min_points: usize,
    ahead: (f64, f64),
) -> Option<(f64, f64)> {
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for e in entries {
        // (encoder x, x on the encoder's reading) of the points in the band.
        let kept = || {
            e.odometry
                .iter()
                .zip(&e.points)
                .filter(|(o, _)| (ahead.0..=ahead.1).contains(&(e.base[0] - o[0])))
                .map(|(o, p)| (o[1], p[0] - o[0] + o[1]))
        };
        let n = kept().count();
        if n < min_points.max(2) {
            continue;
        }
        let (mx, my) = kept().fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let (mx, my) = (mx / n as f64, my / n as f64);
        for (x, y) in kept() {
            sxy += (x - mx) * (y - my);
            sxx += (x - mx) * (x - mx);
        }
    }
    (sxx > 0.0 && sxy.is_finite() && sxx.is_finite()).then(|| (sxy / sxx, sxx))
}

impl SlipEstimate {
    /// Take a frame's register.
    pub fn update<'a>(&mut self, cfg: &SlipTracking, entries: impl IntoIterator<Item = &'a Entry>) {
        if cfg.gain <= 0.0 {
            return;
        }
        let Some((slope, spread)) = pooled_slope(entries, 3, cfg.ahead) else {
            return;
        };
        if spread < cfg.min_spread {
            return;
        }
        self.updates += 1;
        // The points drift by s / (1 + s) per metre the encoder reads.
        let s = slope / (1.0 - slope).max(0.5);
        self.slip = (self.slip + cfg.gain * (s - self.slip)).clamp(-cfg.max, cfg.max);
    }

    /// An odometry step as corrected.
    pub fn step(&self, raw: f64) -> f64 {
        raw / (1.0 + self.slip)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::register::{Register, RegisterConfig};

    const TRACK: SlipTracking = SlipTracking {
        gain: 0.2,
        max: 0.05,
        min_spread: 0.5,
        ahead: (0.3, 1.5),
    };

    /// Spears every 0.2 m seen from 1.5 m ahead to 0.3 m ahead, each frame
    /// 0.03 m on by the truth, the odometry over-reading by `s` and
    /// corrected by the estimate; returns the estimate after `frames`.
    fn drive(s: f64, frames: usize, track: &SlipTracking) -> SlipEstimate {
        let mut reg = Register::new(RegisterConfig {
            d_t: 0.05,
            ..Default::default()
        });
        let mut est = SlipEstimate::default();
        let (mut x_true, mut x_odo, mut raw) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..frames {
            let dx = 0.03;
            x_true += dx;
            raw += dx * (1.0 + s);
            x_odo += est.step(dx * (1.0 + s));
            reg.set_odometry(x_odo, raw);
            let dets: Vec<([f64; 3], Option<f64>)> = (0..200)
                .map(|i| 0.2 * i as f64)
                .filter(|&b| (0.3..1.5).contains(&(b - x_true)))
                .map(|b| ([b + (x_odo - x_true), 0.0, 0.0], Some(0.3)))
                .collect();
            reg.detect_frame(&dets);
            reg.crop(x_odo - 0.5);
            est.update(track, &reg.entries);
        }
        est
    }

    #[test]
    fn the_estimate_finds_the_over_read_and_none_where_there_is_none() {
        for s in [0.01, -0.02, 0.0] {
            let e = drive(s, 600, &TRACK);
            assert!(e.updates > 400, "{e:?}");
            // ŝ ≈ s: the corrected steps are the true ones.
            assert!(((1.0 + s) / (1.0 + e.slip) - 1.0).abs() < 2e-4, "s {s}: {e:?}");
        }
    }

    #[test]
    fn the_estimate_is_held_within_its_bound_and_off_at_zero_gain() {
        let e = drive(0.2, 600, &TRACK);
        assert_eq!(e.slip, TRACK.max);
        let off = SlipTracking { gain: 0.0, ..TRACK };
        assert_eq!(drive(0.01, 100, &off), SlipEstimate::default());
        // Too little spread in the register: no update.
        let picky = SlipTracking {
            min_spread: 1e6,
            ..TRACK
        };
        assert_eq!(drive(0.01, 100, &picky).updates, 0);
    }

    const ALL: (f64, f64) = (-1e9, 1e9);

    #[test]
    fn the_pooled_slope_is_within_entries() {
        let entry = |x0: f64, slope: f64| Entry {
            id: 0,
            points: (0..5).map(|i| [x0 + slope * 0.1 * i as f64, 0.0, 0.0]).collect(),
            odometry: (0..5).map(|i| [10.0 * x0 + 0.1 * i as f64; 2]).collect(),
            lengths: vec![],
            base: [x0, 0.0, 0.0],
            harvestable: false,
            confirmed: false,
            attainable: true,
            harvested: false,
            seen: 0,
        };
        // Two entries far apart, each drifting by 0.01 per metre: their
        // between-entry spread must not enter.
        let (slope, spread) = pooled_slope(&[entry(1.0, 0.01), entry(5.0, 0.01)], 3, ALL).unwrap();
        assert!(
            (slope - 0.01).abs() < 1e-12 && (spread - 0.2).abs() < 1e-12,
            "{slope} {spread}"
        );
        // A point's x is moved back onto the encoder's reading: here the
        // engine's x ran 0.1 m a point behind the encoder's, which the
        // points carry; the slope is the encoder's, 0.01.
        let mut e = entry(1.0, 0.01);
        for (i, (o, p)) in e.odometry.iter_mut().zip(&mut e.points).enumerate() {
            o[0] = o[1] - 0.1 * i as f64;
            p[0] -= 0.1 * i as f64;
        }
        let (slope, _) = pooled_slope(&[e], 3, ALL).unwrap();
        assert!((slope - 0.01).abs() < 1e-12, "{slope}");
        assert!(pooled_slope(&[entry(1.0, 0.01)], 6, ALL).is_none());
        // Points outside the band are left out: the first entry's points
        // are 9.0-9.4 m behind the camera, the second's 45.0-45.4 m.
        let two = [entry(1.0, 0.01), entry(5.0, 0.03)];
        let (near, _) = pooled_slope(&two, 3, (-10.0, -8.0)).unwrap();
        let (far, _) = pooled_slope(&two, 3, (-46.0, -44.0)).unwrap();
        assert!(
            (near - 0.01).abs() < 1e-12 && (far - 0.03).abs() < 1e-12,
            "{near} {far}"
        );
        // Three points of five in the band: with four asked, none count.
        assert!(pooled_slope(&two, 4, (-9.25, -9.0)).is_none());
        assert!(pooled_slope(&two, 3, (-9.25, -9.0)).is_some());
    }
}
